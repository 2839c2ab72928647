//! Wand calibration (in progress).
pub mod bundle;
pub mod detect;
pub mod geometry;
pub mod world;
