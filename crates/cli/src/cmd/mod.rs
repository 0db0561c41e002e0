//! One module per subcommand.

pub mod bench;
pub mod common;
pub mod demo;
pub mod detect;
pub mod eval;
pub mod import;
pub mod measure;
pub mod monitor;
pub mod out_dir;
pub mod sam2;
pub mod serve;
pub mod simulate;
pub mod site;
pub mod telemetry_args;
pub mod verdict;
