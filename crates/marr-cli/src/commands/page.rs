//! The `index.html` page that `recognize --out` and `ecv` write beside their outputs: the
//! command's facts, its pictures linked full size, one interactive 3D view
//! ([`marr::render::viewer`], the vendored three.js beside the page) and every output file.

use anyhow::Result;
use marr::io::output::{write_file, OutputDir};
use marr::pipelines::view::{view_files, ViewFiles};
use marr::render::report_page::{report_page, ReportPicture};
use marr::render::viewer::ViewerScene;

/// The page's 3D view id: its data is `view.js`.
const VIEW_ID: &str = "view";

/// Every file [`write_page`] adds to an output directory (the page, the view's data and
/// the viewer's assets), for [`OutputDir::begin`].
pub fn page_files() -> Vec<String> {
    std::iter::once("index.html".to_string())
        .chain(ViewFiles::names(&[VIEW_ID]))
        .collect()
}

/// What a page shows.
pub struct Page<'a> {
    /// Its title.
    pub title: String,
    /// (what, value) lines.
    pub facts: Vec<(String, String)>,
    /// The PNGs beside it.
    pub pictures: Vec<ReportPicture>,
    /// The 3D view's heading.
    pub heading: String,
    /// The 3D view.
    pub scene: &'a ViewerScene,
    /// The other output files, linked by name.
    pub files: Vec<String>,
}

/// Writes the page and its view's files into the staged `set`.
///
/// # Errors
/// An inconsistent scene, or a file that cannot be written.
pub fn write_page(set: &OutputDir, page: &Page<'_>) -> Result<()> {
    let vf = view_files(&[(VIEW_ID, page.scene)])?;
    for (name, bytes) in &vf.files {
        write_file(&set.path(name), bytes, false)?;
    }
    let html = report_page(
        &page.title,
        &page.facts,
        &page.pictures,
        &[(page.heading.clone(), vf.fragments[0].clone())],
        &page.files,
    );
    write_file(&set.path("index.html"), html.as_bytes(), false)?;
    Ok(())
}
