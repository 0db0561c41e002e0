//! The physics of the span: static catenaries and the galloping motion on top of them.

pub mod catenary;
pub mod modes;

pub use catenary::Catenary;
pub use modes::{ConductorMotion, Displacement, GallopModel};
