//! # marr-viz — pictures of range data and its analyses
//!
//! The "outputs" stage of the architecture, for pictures: **in**, per-pixel scalars, labels
//! and colours on an image grid, `marr-geom` meshes and points with an orthographic view;
//! **out**, [`image::RgbImage`]s and their PNG bytes. It depends on `marr-geom`, and on
//! `marr-ecv` for the pictures of the RGB-D hierarchy; the facade (`marr::render`)
//! re-exports it and writes the PNG bytes whole through `marr-io`.
//!
//! | module | holds |
//! |---|---|
//! | [`colormap`] | [`ColorMap`] (turbo, diverging), [`scalar_image`], [`palette_image`], [`normal_colors`] |
//! | [`labels`] | [`label_color`] (the label palette), [`label_image`], [`label_overlay`] over a shaded range image, the `_preview.png` name of a label PNG |
//! | [`label_png`] | 16-bit grey label PNGs: [`encode_label_png`] (`marr_io::label_png` reads them) |
//! | [`agreement`] | the two-panel picture of how well registered views agree |
//! | [`colorbar`] | a colour bar with min / middle / max values and the unit, drawn right of a scalar picture |
//! | [`legend`] | colour swatch + name per class, drawn right of a categorical picture |
//! | [`raster`] | [`MeshView`], a depth-buffered triangle and point-splat rasteriser, 3D polylines |
//! | [`egi`] | the two hemispheres of an extended Gaussian image |
//! | [`draw`] | pixel-space lines and circles over [`range_background`] (a frame's colour dimmed, or its depth shaded) |
//! | [`ecv`] | pictures of the RGB-D hierarchy over its frame: texlets, surflings, surfaces, edge primitives |
//! | [`text`] | 8 x 8 bitmap text ([`draw_text`]) |
//! | [`plot`] | line plots of a few named curves against one parameter ([`curve_plot`]) |
//! | [`png`] | PNG encoding of a picture ([`encode_png`]) |
//! | [`report_page`] | the `index.html` a command writes beside its outputs: facts, pictures linked full size, 3D views, files |
//! | [`viewer`] | the interactive 3D view of HTML pages: [`ViewerScene`] of [`Layer`]s (points, meshes, lines, pose axes) with colourings and legends, decimated to a stated point budget, emitted as a data script and HTML over the vendored three.js |
//!
//! ## Written by hand, and why
//! Everything here is a few dozen lines over `image`'s pixel buffer, kept in-house on
//! purpose: `plotters`' bitmap backend cannot draw text without a TrueType font from the
//! system (none on a headless CI machine), the mesh renderers of the Rust ecosystem
//! (`wgpu`, `three-d`, `kiss3d`) need a GPU or a window, and no crate offers a tiny
//! software rasteriser with a depth buffer, flat Lambert shading and 8 x 8 bitmap text
//! (`font8x8`'s public-domain glyphs) that writes a PNG on a machine without a display. The
//! colour maps are the published ones: Turbo as Mikhailov's (2019) polynomial fit, the
//! diverging map a blue - white - red ramp symmetric about zero.
//!
//! ## Layout of annotated pictures
//! A colour bar ([`add_color_bar`]) or a legend ([`add_legend`]) only adds columns on the
//! right (and, for a picture too short for them, rows at the bottom): the original picture
//! stays pixel-identical at the top left, so comparisons of pictures remain valid.

pub mod agreement;
pub mod colorbar;
pub mod colormap;
pub mod draw;
pub mod ecv;
pub mod egi;
pub mod error;
pub mod label_png;
pub mod labels;
pub mod legend;
pub mod pages;
pub mod plot;
pub mod png;
pub mod raster;
pub mod report_page;
pub mod text;
pub mod view_files;
pub mod viewer;

pub use agreement::agreement_picture;
pub use colorbar::{add_color_bar, format_value, scalar_image_with_bar, ColorBar};
pub use colormap::{
    normal_colors, palette_image, robust_range, scalar_image, turbo_color, ColorMap, INVALID,
};
pub use draw::{draw_circle, draw_line, range_background, CircleFill};
pub use egi::egi_image;
pub use error::VizError;
pub use label_png::encode_label_png;
pub use labels::{label_color, label_image, label_overlay, preview_path};
pub use legend::{add_legend, LegendEntry};
pub use plot::{curve_plot, Curve, CurvePlot};
pub use png::encode_png;
pub use raster::{draw_polyline, render_mesh, render_points, MeshView};
pub use text::{draw_text, text_width, GLYPH_PX};
pub use viewer::{
    viewer_fragment, viewer_page, Coloring, Layer, ViewFrame, ViewerData, ViewerScene,
    DEFAULT_POINT_BUDGET,
};
