//! The `index.html` page that `recognize --out`, `ecv`, `register --report` and
//! `merge --report` write beside their outputs: the command's facts, its pictures linked
//! full size, one interactive 3D view ([`marr::render::viewer`], the vendored three.js
//! beside the page) and every output file ([`marr::pipelines::pages`] builds the bytes).

use anyhow::Result;
use marr::io::output::{write_file, OutputDir};
use marr::pipelines::pages::{page_file_names, report_page_files, ReportPage};

pub use marr::pipelines::pages::ReportPage as Page;

/// Every file [`write_page`] adds to an output directory (the page, the view's data and
/// the viewer's assets), for [`OutputDir::begin`].
pub fn page_files() -> Vec<String> {
    page_file_names()
}

/// Writes the page and its view's files into the staged `set`.
///
/// # Errors
/// An inconsistent scene, or a file that cannot be written.
pub fn write_page(set: &OutputDir, page: &ReportPage<'_>) -> Result<()> {
    for (name, bytes) in report_page_files(page)? {
        write_file(&set.path(&name), &bytes, false)?;
    }
    Ok(())
}
