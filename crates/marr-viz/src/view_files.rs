//! The files of a page's 3D views: the viewer's assets, one data script per view
//! (`{id}.js`) and each view's HTML fragment.

use crate::viewer::{viewer_fragment, ViewerData, ViewerScene, ASSET_FILES};
use crate::VizError;

/// The files of one or more views to put in a page's folder, and the HTML that shows them.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewFiles {
    /// (file name, contents): one data script per view and the viewer's assets.
    pub files: Vec<(String, Vec<u8>)>,
    /// Per view: its HTML fragment ([`viewer_fragment`]), in order.
    pub fragments: Vec<String>,
    /// Per view: what it shows.
    pub data: Vec<ViewerData>,
}

impl ViewFiles {
    /// The names of every file [`view_files`] writes for views `ids` (the assets and one
    /// `{id}.js` each), for checking outputs before the work.
    pub fn names(ids: &[&str]) -> Vec<String> {
        ASSET_FILES
            .iter()
            .map(|(n, _)| n.to_string())
            .chain(ids.iter().map(|id| format!("{id}.js")))
            .collect()
    }
}

/// The data scripts, assets and fragments of `views` (`(id, scene)`).
///
/// # Errors
/// [`VizError::Viewer`] for an invalid id or an inconsistent layer.
pub fn view_files(views: &[(&str, &ViewerScene)]) -> Result<ViewFiles, VizError> {
    let mut out = ViewFiles {
        files: ASSET_FILES
            .iter()
            .map(|(n, c)| (n.to_string(), c.as_bytes().to_vec()))
            .collect(),
        fragments: Vec::new(),
        data: Vec::new(),
    };
    for (id, scene) in views {
        let mut d = scene.to_data_script(id)?;
        out.fragments
            .push(viewer_fragment(id, &d, scene.point_budget));
        out.files.push((
            format!("{id}.js"),
            std::mem::take(&mut d.script).into_bytes(),
        ));
        out.data.push(d);
    }
    Ok(out)
}
