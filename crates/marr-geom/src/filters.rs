//! Cloud filters: voxel-grid downsampling and statistical outlier removal.
