//! Rendering frames and label masks.

pub mod occluders;
