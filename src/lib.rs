//! facenorm: normalise face images onto a common template and average them
//! into composite portraits.
//!
//! The pipeline is staged: [`landmarks`] reads landmark files, [`transform`]
//! fits similarity, affine or radial-basis maps, [`warp`] resamples images
//! through them, [`template`] provides the target shapes, [`composite`]
//! averages aligned images, and [`pipeline`] runs the stages over a batch.

#![deny(missing_docs)]

pub mod alloc;
pub mod bench;
pub mod compare;
pub mod composite;
pub mod error;
pub mod fsutil;
pub mod landmarks;
pub mod mem;
pub mod pipeline;
pub mod simd;
pub mod synth;
pub mod template;
pub mod tools;
pub mod transform;
pub mod warp;

pub use error::{Error, Location, Result};
pub use landmarks::{Point, Shape};
