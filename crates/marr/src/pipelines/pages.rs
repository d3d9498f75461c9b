//! Report pages of `segment`, `register --report` and `merge --report`: built in
//! [`marr_viz::pages`], re-exported here for the shells.

pub use marr_viz::pages::*;
