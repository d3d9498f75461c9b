//! Stanford `.conf` view-pose files (in progress).
