//! One file per subcommand: argument parsing and file handling over the library's stages.

pub mod batch;
pub mod capture;
pub mod demo;
pub mod flow;
pub mod gas;
pub mod import_displacement;
pub mod init;
pub mod integrate;
pub mod node;
pub mod progress;
pub mod run;
pub mod simulate;
pub mod tomo;
