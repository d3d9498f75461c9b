//! Command-line arguments (clap derive). Lengths on the command line are metres unless a
//! flag says otherwise; angles are degrees.

use clap::{Args, Parser, Subcommand, ValueEnum};
use std::path::PathBuf;

/// marr: 3D vision on range data — range images, depth maps, point clouds and meshes.
#[derive(Debug, Parser)]
#[command(name = "marr", version, about, long_about = None)]
pub struct Cli {
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Show what a file holds: counts, fields, bounding box (m), unit, organised or not, sensor.
    Info {
        /// Input file (format detected from content).
        file: PathBuf,
        /// Print a JSON report instead of text.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// Write an interactive 3D page (WebGL, opens offline) of any files marr reads into a
    /// folder, print its path and open it (`xdg-open`) unless --no-open.
    View(ViewArgs),
    /// Convert between formats (output format from the extension of OUT).
    Convert {
        /// Input file.
        input_file: PathBuf,
        /// Output file (.ply .pcd .obj .stl .off .xyz .png .tiff).
        output: PathBuf,
        /// Unit to write the output in (the input is read in --unit, default metres).
        #[arg(long = "out-unit", value_enum, default_value_t = UnitArg::M)]
        out_unit: UnitArg,
        /// Print a JSON summary (output, format, what it holds, counts, unit).
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
        #[command(flatten)]
        output_args: OutputArgs,
    },
    /// Estimate normals (PCA or robust MCD tangent planes) and write them with the points.
    Normals {
        /// Input file (cloud, range image or mesh vertices).
        input_file: PathBuf,
        /// Output file (.ply or .pcd keep normals).
        output: PathBuf,
        /// Number of nearest neighbours (default 20 when --radius is not given).
        #[arg(long, conflicts_with = "radius")]
        k: Option<usize>,
        /// Neighbourhood radius in metres (instead of --k).
        #[arg(long)]
        radius: Option<f64>,
        /// Robust tangent planes by the minimum covariance determinant (seed 002, §3.3).
        #[arg(long)]
        robust: bool,
        /// Orient normals towards this viewpoint, "X,Y,Z" in metres in the cloud's frame
        /// (default: the file's sensor pose, else consistent propagation over the k-NN graph).
        #[arg(long, value_parser = parse_xyz, allow_hyphen_values = true)]
        viewpoint: Option<[f64; 3]>,
        /// Print a JSON summary.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
        #[command(flatten)]
        output_args: OutputArgs,
    },
    /// Estimate principal curvatures, H, K, shape index and curvedness.
    ///
    /// Writes a PLY with per-point k1 k2 H K shape_index curvedness (1/m); for range images
    /// also false-colour PNGs of H, K and shape index (each with a colour bar: values and
    /// unit) and the HK class map (with a legend of the classes present) next to OUT.
    Curvature {
        /// Input file.
        input_file: PathBuf,
        /// Output PLY.
        output: PathBuf,
        /// Estimator (default: bicubic for range images, quadric for clouds, mesh for meshes).
        #[arg(long, value_enum)]
        estimator: Option<EstimatorArg>,
        /// Curvature-consistency smoothing iterations for range images (default 15, seed 001
        /// §4.1.2; 0 = off). Unsmoothed 5 x 5 fits on a noisy 80 mm sphere err by 30 %.
        #[arg(long, default_value_t = 15)]
        smooth: usize,
        /// Neighbours for the cloud estimator.
        #[arg(long, default_value_t = 20)]
        k: usize,
        /// Shape index: points with both |k1|, |k2| below this (1/m) are labelled planar.
        #[arg(long, default_value_t = 0.1)]
        planar_threshold: f64,
        /// Do not write the PNG pictures.
        #[arg(long)]
        no_pictures: bool,
        /// Print a JSON summary.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
        #[command(flatten)]
        output_args: OutputArgs,
    },
    /// Voxel-grid downsampling (centroid of each occupied voxel).
    Downsample {
        /// Input file.
        input_file: PathBuf,
        /// Output file.
        output: PathBuf,
        /// Voxel edge length in metres.
        #[arg(long)]
        voxel: f64,
        /// Print a JSON summary.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
        #[command(flatten)]
        output_args: OutputArgs,
    },
    /// Benchmarks against peer tools (Open3D from PyPI when importable; recognize: OpenCV
    /// PPF and FPFH + RANSAC), same run, same data.
    Bench {
        /// What to benchmark.
        #[arg(value_enum)]
        what: BenchWhat,
        /// Number of points.
        #[arg(long, default_value_t = 1_000_000)]
        points: usize,
        /// Neighbours (normals).
        #[arg(long, default_value_t = 20)]
        k: usize,
        /// Repetitions (best time reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Skip the peer measurement.
        #[arg(long, alias = "no-peers")]
        no_peer: bool,
        /// Python interpreter used for the peer (needs `open3d` importable; recognize:
        /// `cv2` from opencv-contrib-python-headless).
        #[arg(long, default_value = "python3")]
        python: String,
        /// Data folder holding stanford-bunny/data (icp) and the shared meshes (recognize;
        /// `MARR_DATA_DIR` wins when set).
        #[arg(long, default_value = "../shared/data")]
        data: PathBuf,
        /// recognize: objects in the database.
        #[arg(long, default_value_t = 20)]
        objects: usize,
        /// recognize: views rendered per database object.
        #[arg(long, default_value_t = 320)]
        views: usize,
        /// recognize: query views per object.
        #[arg(long, default_value_t = 5)]
        queries: usize,
        /// recognize: objects left out of the database (their views must be rejected).
        #[arg(long, default_value_t = 2)]
        unknown: usize,
        /// recognize: seed of the query viewpoints and noise.
        #[arg(long, default_value_t = 7)]
        seed: u64,
        /// recognize: who renders the queries (open3d: Open3D's ray caster via
        /// crates/marr/scripts/render_open3d.py, needs `open3d` importable by --python).
        #[arg(long, value_enum, default_value_t = crate::commands::bench_recognize::QueryRenderer::Marr)]
        renderer: crate::commands::bench_recognize::QueryRenderer,
        /// batch: number of simulated scans.
        #[arg(long, default_value_t = 100)]
        files: usize,
        /// triangulate: tolerance (metres) of marr's reconstruction and of the scores.
        #[arg(long, default_value_t = 0.0005)]
        tolerance: f64,
        /// recognize: folder for the JSON report (bench-recognize.json) and the work files
        /// (database, peer PLYs), kept after the run.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print a JSON summary.
        #[arg(long)]
        json: bool,
    },
    /// Rigid registration of SOURCE onto TARGET by ICP (seed 002 §2.1); prints
    /// target_from_source, RMSE, inlier fraction, iterations and why it stopped.
    Register {
        /// The cloud, range image or mesh to move.
        source: PathBuf,
        /// The fixed cloud, range image or mesh.
        target: PathBuf,
        /// Error metric (with --global: of the ICP refinement).
        #[arg(long, value_enum, default_value_t = MethodArg::PointToPlane)]
        method: MethodArg,
        /// Starting target_from_source: a 4x4 JSON matrix or a Stanford .conf file.
        #[arg(long, conflicts_with = "global")]
        init: Option<PathBuf>,
        /// No initial guess: FPFH + RANSAC global alignment, then ICP refinement.
        #[arg(long)]
        global: bool,
        /// Global alignment voxel (metres; default 1/70 of the target's bounding-box diagonal).
        #[arg(long, requires = "global")]
        voxel: Option<f64>,
        /// Largest correspondence distance at the finest level (metres; with --global: of
        /// the ICP refinement, default 1.5 voxels).
        #[arg(long)]
        max_distance: Option<f64>,
        /// Iteration limit (with --global: of the ICP refinement).
        #[arg(long)]
        iterations: Option<usize>,
        /// Normal-compatibility angle (degrees; default 10, seed 002 §2.1: 5-10): pairs whose
        /// normals differ more are rejected.
        #[arg(long, conflicts_with = "global")]
        normal_angle: Option<f64>,
        /// Lower the normal-compatibility angle to this (degrees) once ICP has converged at
        /// --normal-angle, and converge again (seed 002 §2.1; off by default: on the bunny
        /// pairs it measured no better, see README).
        #[arg(long, conflicts_with = "global")]
        normal_angle_final: Option<f64>,
        /// Write the moved source here (PLY/PCD/...).
        #[arg(long)]
        aligned: Option<PathBuf>,
        /// Write the pose here as JSON (4x4) and, beside it, Stanford .conf.
        #[arg(long)]
        pose_out: Option<PathBuf>,
        /// Also write a report page into this directory (created; replaced whole, an
        /// existing one only with --force): index.html with the facts (RMSE, inlier
        /// fraction, stop reason, the 4x4 pose) and a 3D view of the target and of the
        /// source before and after, in different colours (openable offline), plus
        /// pose.json and summary.json.
        #[arg(long)]
        report: Option<PathBuf>,
        /// Print the JSON summary.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
        #[command(flatten)]
        output_args: OutputArgs,
    },
    /// Merge range views into one model (seed 002 §2.1): sequential registration against the
    /// growing model, then joint refinement over all overlapping pairs. Writes MODEL plus the
    /// per-view poses as MODEL.conf and MODEL.poses.json, and MODEL.png: the views coloured
    /// by view and by how far each lies from the others (agree_mm: the median distance to
    /// the nearest other view along the normal, over the overlap).
    Merge {
        /// Views (range scans or clouds).
        #[arg(required = true, num_args = 2..)]
        views: Vec<PathBuf>,
        /// Approximate poses: Stanford .conf, a Redwood/Open3D trajectory .log (record i =
        /// the i-th view), or JSON of 4x4 world_from_view matrices; views without one are
        /// placed by global alignment.
        #[arg(long)]
        poses: Option<PathBuf>,
        /// Output model (PLY/PCD/...).
        #[arg(long)]
        out: PathBuf,
        /// Replace existing outputs.
        #[arg(long)]
        force: bool,
        /// Print the JSON summary.
        #[arg(long)]
        json: bool,
        /// World frame of the written poses: `fit-given` moves all poses together onto the
        /// pose file's in the least-squares sense (the set-up's frame, from every given
        /// pose); `first-view` keeps the first posed view exactly where its pose put it.
        /// Relative poses and the model's shape are the same either way.
        #[arg(long, value_enum, default_value_t = GaugeArg::FitGiven)]
        gauge: GaugeArg,
        /// Also write a report page into this directory (created; replaced whole, an
        /// existing one only with --force): index.html with the per-view facts, the views
        /// picture and a 3D view of each view at its pose coloured by view and the merged
        /// model as a layer (openable offline), plus poses.json and summary.json.
        #[arg(long)]
        report: Option<PathBuf>,
        #[command(flatten)]
        input: InputArgs,
    },
    /// Triangulate a range image or cloud so that every point lies within TOLERANCE of the
    /// mesh (seed 002 §3.2): range images and height-field clouds over their grid or plane,
    /// cutting triangles across depth jumps; any other cloud (a whole object, e.g. `marr
    /// merge` output) by the restricted 3D Delaunay triangulation, normals estimated and
    /// oriented outward when absent. Points left uncovered, outliers, data gaps and
    /// non-manifold pieces skipped are counted in the summary.
    Triangulate {
        /// Range image or cloud.
        input_file: PathBuf,
        /// Tolerance (metres).
        #[arg(long, default_value_t = 0.0005)]
        tolerance: f64,
        /// Output mesh (.ply .obj .stl .off).
        #[arg(long)]
        out: PathBuf,
        /// Output the smooth Clough-Tocher Bezier surface (G1) tessellated with N steps per
        /// patch edge instead of the triangulation (range images and height fields only).
        #[arg(long)]
        smooth: Option<usize>,
        /// Replace an existing output.
        #[arg(long)]
        force: bool,
        /// Print the JSON summary.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// Score a segmentation against ground truth with the Hoover et al. (1996) metrics:
    /// correct detections, over- and under-segmentation, missed and noise regions at the
    /// compare tolerance T, and the angle error between adjacent correctly detected planes.
    EvalSeg {
        /// Ground-truth label image (8- or 16-bit grey PNG, 0 = unlabelled), or a labelled
        /// cloud (PLY / PCD with a per-point `label` field) for point labels.
        #[arg(long)]
        gt: PathBuf,
        /// Machine segmentation label image (same size), or a labelled cloud of the same
        /// points in the same order (`marr segment`'s `segments.ply` on a cloud).
        #[arg(long)]
        seg: PathBuf,
        /// Compare tolerance T (0.5 < T <= 1).
        #[arg(long, default_value_t = 0.8)]
        tolerance: f64,
        /// Range image of the scene, for the angle error between adjacent planes.
        #[arg(long)]
        range: Option<PathBuf>,
        /// Ground-truth regions smaller than this many pixels are left out.
        #[arg(long, default_value_t = 1)]
        min_region_px: usize,
        /// Take every ground-truth label as one region even when it is split into
        /// several patches (default: each connected patch of a label is a region, as in
        /// Hoover et al.; runs of up to 3 unlabelled pixels do not split a patch, and
        /// specks under 10 pixels of a label with a larger patch are left out).
        #[arg(long)]
        gt_as_labels: bool,
        /// Sweep T from 0.51 to 0.95 and plot the five curves into this PNG.
        #[arg(long)]
        sweep: Option<PathBuf>,
        /// Replace an existing plot.
        #[arg(long)]
        force: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Fit a trimmed tensor-product NURBS surface to a range image or cloud within TOLERANCE
    /// (seed 002 §3.4) and write it for CAD systems as IGES (.igs) or STEP (.step).
    FitSurface {
        /// Range image or height-field cloud.
        input_file: PathBuf,
        /// Largest allowed distance of any point from the surface (metres).
        #[arg(long, default_value_t = 0.0005)]
        tolerance: f64,
        /// Range noise of the data (metres, 1 sigma along the rays). Default: measured, on a
        /// range image by fourth differences, on a cloud by local quadric fits.
        #[arg(long)]
        noise_sigma: Option<f64>,
        /// Refine wherever a point is beyond the tolerance, even where the residuals are
        /// the data's noise (the seed's plain rule; with a tolerance under the noise the
        /// surface then follows the noise up to the control-point cap).
        #[arg(long)]
        no_noise_test: bool,
        /// Output: FILE.igs / FILE.iges or FILE.step / FILE.stp.
        #[arg(long)]
        out: PathBuf,
        /// Replace an existing output.
        #[arg(long)]
        force: bool,
        /// Print the JSON summary.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// Segment a range image into planes and quadrics and extract a B-rep (seed 003): writes
    /// labels.png (16-bit, 0 = no surface), labels_preview.png (the labels in colour),
    /// overlay.png, segments.ply, brep.json, model.step and report.json into DIR, with
    /// index.html: a page (openable offline) of the facts, the pictures and a 3D view of the
    /// points by segment, the fitted surfaces and the B-rep curves. An unorganised cloud
    /// (PLY, PCD, XYZ) is segmented over a k-NN graph: segments.ply (every point, coloured,
    /// int label), report.json (regions, tau used) and index.html. The directory is
    /// replaced whole (with --force) or left as it was.
    Segment {
        /// Range image (organised PCD, Stanford scan PLY, depth PNG with --intrinsics, ...)
        /// or unorganised point cloud.
        range_image: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// JSON parameters: {"segment": {...}, "brep": {...}} or a flat partial SegmentParams
        /// (e.g. {"tau_m": 0.001}; use `marr estimate-tau` on an image of a plane).
        #[arg(long)]
        params: Option<PathBuf>,
        /// Distance threshold tau in metres (the sensor's 95th-percentile residual; overrides
        /// the default and --params; `marr estimate-tau` measures it).
        #[arg(long)]
        tau: Option<f64>,
        /// Replace existing outputs.
        #[arg(long)]
        force: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// The RGB-D surface hierarchy of one frame (seed 004): 2D and 3D texlets, surflings,
    /// surfaces. Writes texlets.ply, surflings.ply, surfaces.json, report.json and pictures
    /// of each level over the colour image into --out. Exit code 2 on errors.
    Ecv {
        /// Depth image (PNG/TIFF with --intrinsics and --depth-preset), organised PCD (XYZ or
        /// XYZRGB) or range-grid PLY. Colour: --color, else the entry of an association file
        /// (rgbd.match, associations.txt) beside the frame, else the frame's own.
        frame: PathBuf,
        /// Colour image registered to the depth pixel for pixel (PNG, JPEG, TIFF).
        #[arg(long)]
        color: Option<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Stop after this level.
        #[arg(long, value_enum, default_value_t = EcvLevelArg::Surfaces)]
        level: EcvLevelArg,
        /// Replace existing outputs.
        #[arg(long)]
        force: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// Grasp hypotheses for unknown objects in one RGB-D view (seed 004 §5.1): edge-based
    /// (pairs of co-planar contours), surface-based (PCA of a surface) and boundary-based
    /// (boundary surflings), each placed on the measured points and scored (force closure at
    /// friction 0.5, stability, clearance). Writes grasps.json (grasps sorted by score) and
    /// grasps.png (the five best over the view) into --out. Exit code 2 on errors.
    Grasps {
        /// Depth image (PNG/TIFF with --intrinsics and --depth-preset), organised PCD (XYZ or
        /// XYZRGB) or range-grid PLY (as `marr ecv`).
        frame: PathBuf,
        /// Colour image registered to the depth pixel for pixel (PNG, JPEG, TIFF); without it,
        /// the frame's association file entry or its own colour (edge-based grasps need one).
        #[arg(long)]
        color: Option<PathBuf>,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// The gripper.
        #[arg(long, value_enum, default_value_t = GripperArg::Parallel)]
        gripper: GripperArg,
        /// Widest opening of the gripper (metres).
        #[arg(long, default_value_t = 0.10)]
        max_width: f64,
        /// Replace existing outputs.
        #[arg(long)]
        force: bool,
        /// Print grasps.json to standard output.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// The pose between two RGB-D frames from their ECV hierarchies (seed 004 §5.3), with no
    /// initial guess: texlet descriptors (colour-difference and angle histograms), 3-point
    /// RANSAC validated on the texlets, ICP of the texlets. Prints target_from_source (4 x 4,
    /// metres), matches, inliers, validation and timings. Exit code 2 on errors.
    EcvPose {
        /// The frame to move (depth image, organised PCD, range-grid PLY; as `marr ecv`).
        source: PathBuf,
        /// The fixed frame.
        target: PathBuf,
        /// Colour image of the source (else its association file entry or its own colour).
        #[arg(long)]
        source_color: Option<PathBuf>,
        /// Colour image of the target.
        #[arg(long)]
        target_color: Option<PathBuf>,
        /// Skip the ICP refinement of the RANSAC pose.
        #[arg(long)]
        no_refine: bool,
        /// Write the pose here as JSON (4 x 4) and, beside it, Stanford .conf.
        #[arg(long)]
        pose_out: Option<PathBuf>,
        /// Replace an existing --pose-out.
        #[arg(long)]
        force: bool,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// Estimate the segmentation distance threshold tau (the 95th-percentile residual of the
    /// sensor, seed 003) from a range image or a point cloud of a known plane or sphere.
    EstimateTau {
        /// Range image or point cloud of a plane or a sphere (every point on the target).
        image: PathBuf,
        /// What the image shows.
        #[arg(long, value_enum, default_value_t = ShapeArg::Plane)]
        shape: ShapeArg,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        input: InputArgs,
    },
    /// Seed-000 vision models of a CAD model (file or built-in part): EGI, edges,
    /// generalized cylinders, part decomposition; pictures and JSON into a directory.
    Represent {
        /// A mesh file (OBJ, STL, PLY, OFF) or a built-in part name (`marr db parts`).
        model: std::ffi::OsString,
        /// EGI finest level: 20 * 4^LEVEL cells (0-7).
        #[arg(long)]
        egi: Option<usize>,
        /// Also one EGI per labelled part of the mesh.
        #[arg(long)]
        egi_per_part: bool,
        /// Generalized cylinders by iterative splitting.
        #[arg(long)]
        gc: bool,
        /// Polyhedral edges (dihedral angle above 30 degrees).
        #[arg(long)]
        edges: bool,
        /// Part decomposition at zero crossings of K and concave creases.
        #[arg(long)]
        decompose: bool,
        /// Output directory (pictures and JSON).
        #[arg(long)]
        out: PathBuf,
        /// Replace existing output files.
        #[arg(long)]
        force: bool,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
        /// Unit of the model file's coordinates.
        #[arg(long, value_enum)]
        unit: Option<UnitArg>,
    },
    /// Simulate a range sensor over a CAD model (file or built-in part): writes the range
    /// image as an organised binary PCD (NaN = no return) and the ground-truth surface labels
    /// as a 16-bit PNG beside it (`<OUT stem>_labels.png`), with a coloured preview of them
    /// (`<OUT stem>_labels_preview.png`).
    Scan {
        /// A mesh file or a built-in part name.
        model: std::ffi::OsString,
        /// Sensor model.
        #[arg(long, value_enum, default_value_t = SensorArg::Pinhole)]
        sensor: SensorArg,
        /// Sensor pose: a JSON file with a 4x4 world_from_sensor matrix (rows, metres), or
        /// "AZIMUTH,ELEVATION,DISTANCE" (degrees, degrees, metres) looking at the model centre.
        /// Default: from +z, far enough to see the whole model.
        #[arg(long, allow_hyphen_values = true)]
        pose: Option<String>,
        /// Image size "WIDTHxHEIGHT" (default 640x480; 256x256 for triangulation).
        #[arg(long)]
        size: Option<String>,
        /// Orthographic pixel spacing (metres; default: fit the model).
        #[arg(long)]
        spacing: Option<f64>,
        /// Noise: none, abw (structured light, 0.5 mm), perceptron (time of flight, 2 mm).
        #[arg(long, value_enum, default_value_t = NoiseArg::None)]
        noise: NoiseArg,
        /// Override the Gaussian range noise (metres).
        #[arg(long)]
        sigma: Option<f64>,
        /// Noise seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output PCD.
        #[arg(long)]
        out: PathBuf,
        /// Replace existing outputs.
        #[arg(long)]
        force: bool,
        /// Print a JSON summary.
        #[arg(long)]
        json: bool,
        /// Unit of the model file's coordinates.
        #[arg(long, value_enum)]
        unit: Option<UnitArg>,
        /// Ground truth per CAD surface for a real mesh: its STEP B-rep (.step/.stp) or ABC
        /// features file (.yml); without it a mesh file's labels are its triangles (or the
        /// file's own face labels).
        #[arg(long)]
        labels_from: Option<PathBuf>,
    },
    /// The model database (SQLite): add, list, show, remove objects.
    Db {
        /// What to do.
        #[command(subcommand)]
        action: DbAction,
        /// Database file.
        #[arg(long, global = true, default_value = "marr-models.sqlite")]
        db: PathBuf,
        /// Print JSON.
        #[arg(long, global = true)]
        json: bool,
    },
    /// Recognise the object(s) in a range view against a model database (COSMOS, seed 001)
    /// and find the pose; exit 0 when something is recognised, 1 when nothing is, 2 on
    /// errors.
    Recognize(RecognizeArgs),
    /// Name the object in a view (or in several registered views combined) with the
    /// database's random forest over texlet relation histograms (seed 004 §5.2), trained
    /// on the stored views on first use and kept in the database; prints `object`, the
    /// class probabilities and the relations that mattered most. Exit 0 classified, 1 a
    /// low-confidence answer (possibly an object not in the database), 2 errors.
    Classify(ClassifyArgs),
    /// Run a per-file command over every file of a folder, in parallel and resumable:
    /// outputs go to --out (one per input, named after it), finished outputs are skipped on
    /// a rerun, each file's outcome (and any failure's message) is recorded in
    /// `--out/batch.json`. Arguments after `--` are passed to every run (e.g. `marr batch
    /// downsample --input scans --out small -- --voxel 0.005`).
    Batch(BatchArgs),
    /// The main job on built-in data: an analytic scene through normals and curvature,
    /// with a summary, pictures and an HTML report.
    Demo {
        /// Output directory (created; existing files are replaced only with --force).
        #[arg(long, default_value = "marr-demo")]
        out: PathBuf,
        /// Replace existing output files.
        #[arg(long)]
        force: bool,
        /// Print a JSON summary.
        #[arg(long)]
        json: bool,
    },
}

/// ICP metrics (the names are the CLI's `--method` values).
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
#[allow(clippy::enum_variant_names)]
pub enum MethodArg {
    /// Closed-form quaternion (Horn) on point pairs.
    PointToPoint,
    /// Linearised point-to-plane least squares.
    PointToPlane,
    /// Closest point on the target mesh's triangles (needs a mesh target).
    PointToTriangle,
}

/// World frame of `marr merge`'s poses.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum GaugeArg {
    /// Fitted to all given poses (least squares over the views' points).
    FitGiven,
    /// The first posed view's (or the first view's) frame.
    FirstView,
}

/// Known shapes for tau estimation.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum ShapeArg {
    /// A plane.
    Plane,
    /// A sphere.
    Sphere,
}

/// Simulated sensors.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum SensorArg {
    /// Perspective camera (PrimeSense intrinsics scaled to the image size).
    Pinhole,
    /// Parallel rays along the viewing direction.
    Ortho,
    /// Scanning laser-stripe triangulation (laser and camera must both see a point).
    Triangulation,
}

/// Noise presets.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum NoiseArg {
    /// Exact ranges.
    None,
    /// ABW-like structured light (0.5 mm, grazing dropouts).
    Abw,
    /// Perceptron-like time of flight (2 mm, mixed pixels).
    Perceptron,
}

/// The arguments of `marr classify`.
#[derive(Debug, Args)]
pub struct ClassifyArgs {
    /// Query view(s): organised PCD/PLY, depth PNG with --intrinsics, or a sensor-frame
    /// cloud. Several views are combined in one frame with --poses (the paper's
    /// multi-camera cell).
    #[arg(required = true, num_args = 1..)]
    pub queries: Vec<PathBuf>,
    /// Model database built by `marr db add`.
    #[arg(long, default_value = "marr-models.sqlite")]
    pub db: PathBuf,
    /// world_from_view of each query (Stanford .conf, a trajectory .log, or JSON, as
    /// `marr merge --poses`); needed for more than one view.
    #[arg(long)]
    pub poses: Option<PathBuf>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub input: InputArgs,
}

/// The arguments of `marr recognize`.
#[derive(Debug, Args)]
pub struct RecognizeArgs {
    /// Range view: organised PCD/PLY, depth PNG with --intrinsics, or an unorganised
    /// sensor-frame cloud (projected through a virtual pinhole at the origin).
    pub range_image: PathBuf,
    /// Model database built by `marr db add`.
    #[arg(long, default_value = "marr-models.sqlite")]
    pub db: PathBuf,
    /// Candidates listed (the verified views, best first).
    #[arg(long, default_value_t = 5)]
    pub top: usize,
    /// Coarse pose: matched patches' normals and centroids (seed 001) or the EGI
    /// orientation (seed 000); line-of-sight rolls back either up.
    #[arg(long, value_enum, default_value_t = CoarseArg::Patches)]
    pub coarse: CoarseArg,
    /// Split the view into object hypotheses (support planes removed, components above
    /// them): auto splits when a support plane is found.
    #[arg(long, value_enum, default_value_t = ClutterArg::Auto)]
    pub clutter: ClutterArg,
    /// Write recognized.png (the query with the recognised models at their poses) and
    /// recognition.json here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace existing output files.
    #[arg(long)]
    pub force: bool,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub input: InputArgs,
}

/// The arguments of `marr batch`.
#[derive(Debug, Args)]
pub struct BatchArgs {
    /// The command run on each file. Its output per input file NAME.EXT: convert, normals,
    /// curvature, downsample: `OUT/NAME.<--to>`; triangulate: `OUT/NAME.ply`; fit-surface:
    /// `OUT/NAME.step`; segment, ecv: the directory `OUT/NAME/`; info, estimate-tau,
    /// recognize: their `--json` report as `OUT/NAME.json`.
    #[arg(value_enum)]
    pub command: BatchCommandArg,
    /// Folder of input files (not recursive; hidden files, marr's temporaries and the label
    /// pictures `marr scan` writes beside its scans, `*_labels.png` and
    /// `*_labels_preview.png`, are left out).
    #[arg(long)]
    pub input: PathBuf,
    /// Output folder (created if missing; its parent must exist).
    #[arg(long)]
    pub out: PathBuf,
    /// Files processed at once (default: the number of cores). Each run gets
    /// cores / jobs threads (at least 1) unless RAYON_NUM_THREADS is set.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Only inputs with these extensions, comma-separated (default: every extension marr
    /// reads: ply pcd obj stl off xyz pts txt xyzn xyzrgb vtk png tif tiff).
    #[arg(long, value_delimiter = ',')]
    pub ext: Vec<String>,
    /// Extension of file outputs (convert: required; normals, curvature: default ply;
    /// downsample: default the input's; triangulate: ply; fit-surface: step).
    #[arg(long)]
    pub to: Option<String>,
    /// Rerun every file, replacing existing outputs (passes --force to each run).
    #[arg(long)]
    pub force: bool,
    /// Print batch.json to stdout as well.
    #[arg(long)]
    pub json: bool,
    /// Arguments given to every run of COMMAND (after `--`).
    #[arg(last = true, allow_hyphen_values = true)]
    pub args: Vec<std::ffi::OsString>,
}

/// Per-file commands `marr batch` runs.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum BatchCommandArg {
    /// `marr info --json`.
    Info,
    /// `marr convert` (needs --to).
    Convert,
    /// `marr normals`.
    Normals,
    /// `marr curvature`.
    Curvature,
    /// `marr downsample` (pass `-- --voxel V`).
    Downsample,
    /// `marr triangulate`.
    Triangulate,
    /// `marr fit-surface`.
    FitSurface,
    /// `marr segment`.
    Segment,
    /// `marr ecv`.
    Ecv,
    /// `marr estimate-tau --json`.
    EstimateTau,
    /// `marr recognize --json` (pass `-- --db DB`; "nothing recognised", exit 1, is a result).
    Recognize,
}

/// Coarse pose methods of `marr recognize`.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum CoarseArg {
    /// Normals and centroids of matched patch groups.
    Patches,
    /// Orientation of the extended Gaussian images.
    Egi,
}

/// Clutter handling of `marr recognize`.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum ClutterArg {
    /// Split when a support plane is found.
    Auto,
    /// Always split.
    On,
    /// The whole view is one object.
    Off,
}

/// `marr db` actions.
#[derive(Debug, Subcommand)]
pub enum DbAction {
    /// Add a CAD file or built-in part with all its representations (one transaction).
    Add {
        /// A mesh file or a built-in part name.
        model: std::ffi::OsString,
        /// Object name (default: part name or file stem).
        #[arg(long)]
        name: Option<String>,
        /// Views rendered on the viewing sphere and stored with their COSMOS features for
        /// `marr recognize` (224 x 224 pinhole at 3 bounding radii, the bounding sphere 200 px
        /// wide, 0.2 mm range noise; 0 = none).
        #[arg(long, default_value_t = 320)]
        views: usize,
        /// Unit of the file's coordinates.
        #[arg(long, value_enum)]
        unit: Option<UnitArg>,
    },
    /// List the objects.
    List,
    /// Show one object.
    Show {
        /// Object name.
        name: String,
    },
    /// Remove an object with its representations and views.
    Remove {
        /// Object name.
        name: String,
    },
    /// List the built-in parts.
    Parts,
}

/// What `marr bench` measures.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BenchWhat {
    /// Normal estimation, k-NN PCA (vs Open3D `estimate_normals` with KDTreeSearchParamKNN).
    Normals,
    /// Normals with consistent orientation and no viewpoint: k-NN PCA, then propagation over
    /// the minimum spanning tree of the 10-NN graph (vs Open3D `estimate_normals` then
    /// `orient_normals_consistent_tangent_plane(10)`).
    Orient,
    /// Binary PLY read throughput (vs Open3D `read_point_cloud`).
    PlyRead,
    /// FPFH + RANSAC global alignment of bun045 onto bun000 (vs Open3D
    /// `registration_ransac_based_on_feature_matching`; needs ../shared/data or --data).
    Global,
    /// Point-to-plane ICP on the Stanford bunny pair bun000 -> bun045 from 5 deg / 5 mm off
    /// (vs Open3D `registration_icp`; needs ../shared/data or --data).
    Icp,
    /// COSMOS recognition on a database of built-in parts and shared CAD meshes, queried
    /// with unseen simulated views (vs OpenCV point-pair features, one detector per model,
    /// and FPFH + RANSAC against every model); top-1, ADD-S pose accuracy, rejection of
    /// objects left out, seconds per stage.
    Recognize,
    /// The ECV surface hierarchy (seed 004) on Open3D's four Redwood RGB-D frames (needs
    /// ../shared/data or --data): texlet-level rate and hierarchy seconds per 640 x 480
    /// frame, best of --repeat (targets: texlets >= 30 Hz, hierarchy <= 0.3 s).
    Ecv,
    /// Segmentation of an unorganised cloud (the 512 x 512 bench view flattened and
    /// shuffled, 262,144 points, simulator ground truth): marr's region growing vs Open3D's
    /// iterative RANSAC `segment_plane` at the same tau; Hoover correct detections at
    /// T = 0.8, seconds and their ratio.
    SegmentCloud,
    /// `marr batch` over --files simulated 320 x 240 scans of built-in parts (normals, then
    /// segment) against a serial shell-style loop of the same single runs (each with every
    /// core), same files, same run; outputs compared byte for byte.
    Batch,
    /// Whole-object surface reconstruction of the 8 merged Stanford bunny scans (`marr
    /// triangulate` at --tolerance) against Open3D's Poisson (depth 9) and ball-pivoting
    /// reconstructions of the same points (needs ../shared/data or --data): seconds,
    /// vertices, distance of the points to each mesh, Hausdorff to bun_zipper, ratio.
    Triangulate,
    /// Object classification from texlet relation histograms (seed 004 §5.2): the learning
    /// curve (accuracy on held-out views from another camera against training views per
    /// object, one view and three registered views), like the paper's Fig. 15(b). Uses
    /// --objects, --views (the largest training set), --queries, --seed, --out.
    Classify,
}

/// Grippers (`marr grasps --gripper`).
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum GripperArg {
    /// A parallel-jaw (two-finger) gripper.
    Parallel,
    /// A three-finger hand.
    ThreeFinger,
}

/// Levels of the ECV hierarchy (`marr ecv --level`).
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum EcvLevelArg {
    /// 2D and 3D texlets.
    Texlets,
    /// Up to surflings.
    Surflings,
    /// Up to surfaces.
    Surfaces,
}

/// Curvature estimators.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum EstimatorArg {
    /// Range images: least-squares bicubic on a 5x5 window (seed 001 §4.1.2).
    Bicubic,
    /// Range images: least-squares quadric on a 5x5 window.
    Quadric,
    /// Range images: finite differences of depth (seed 000).
    FiniteDifference,
    /// Clouds: local quadric in each point's tangent frame.
    CloudQuadric,
    /// Meshes: discrete operators (cotangent Laplacian, angle deficit).
    Mesh,
}

/// A length unit.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum UnitArg {
    /// Metres.
    M,
    /// Millimetres.
    Mm,
    /// Centimetres.
    Cm,
    /// Inches.
    In,
}

impl UnitArg {
    /// The library unit.
    pub fn unit(self) -> marr::io::LengthUnit {
        match self {
            UnitArg::M => marr::io::LengthUnit::Metre,
            UnitArg::Mm => marr::io::LengthUnit::Millimetre,
            UnitArg::Cm => marr::io::LengthUnit::Centimetre,
            UnitArg::In => marr::io::LengthUnit::Inch,
        }
    }
}

/// Depth encodings of the common RGB-D datasets.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum DepthPreset {
    /// Redwood / PrimeSense / Kinect: millimetres (1000 per metre).
    Redwood,
    /// TUM RGB-D: 5000 per metre.
    Tum,
    /// SUN RGB-D: millimetres with the 16 bits rotated (`((v >> 3) | (v << 13)) & 0xFFFF`).
    Sun,
}

/// Options for reading inputs.
#[derive(Debug, Clone, Args)]
pub struct InputArgs {
    /// Unit of the input's coordinates (formats without a unit are read as metres).
    #[arg(long, value_enum)]
    pub unit: Option<UnitArg>,
    /// Depth images: dataset convention for the stored depth unit.
    #[arg(long, value_enum, conflicts_with = "depth_scale")]
    pub depth_preset: Option<DepthPreset>,
    /// Depth images: stored units per metre (default 1000).
    #[arg(long)]
    pub depth_scale: Option<f64>,
    /// Depth images: Open3D camera intrinsics JSON (default PrimeSense 525/525/319.5/239.5).
    #[arg(long)]
    pub intrinsics: Option<PathBuf>,
}

/// `marr view FILE...`.
#[derive(Debug, Clone, Args)]
pub struct ViewArgs {
    /// Files to show (any format marr reads), one layer each.
    #[arg(required = true)]
    pub files: Vec<PathBuf>,
    /// Output folder (created; an existing non-empty folder is replaced only with --force).
    #[arg(long, default_value = "marr-view")]
    pub out: PathBuf,
    /// Replace an existing non-empty output folder.
    #[arg(long)]
    pub force: bool,
    /// Do not open the page in a browser.
    #[arg(long)]
    pub no_open: bool,
    /// Most points shown over all files (evenly spaced; the full files are linked).
    #[arg(long, default_value_t = marr::render::viewer::DEFAULT_POINT_BUDGET)]
    pub budget: usize,
    /// Print a JSON summary.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub input: InputArgs,
}

/// Options for writing outputs.
#[derive(Debug, Clone, Args)]
pub struct OutputArgs {
    /// Output encoding (where the format has a choice).
    #[arg(long, value_enum, default_value_t = EncodingArg::Binary)]
    pub encoding: EncodingArg,
    /// Replace existing output files.
    #[arg(long)]
    pub force: bool,
}

/// Output encodings.
#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum EncodingArg {
    /// Text.
    Ascii,
    /// Little-endian binary.
    Binary,
    /// Big-endian binary (PLY).
    BinaryBe,
    /// PCD binary_compressed (LZF).
    Compressed,
}

fn parse_xyz(s: &str) -> Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().map_err(|e| format!("{t:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!("expected three finite numbers X,Y,Z, got {s:?}")),
    }
}
