//! Inverse maps: closed form for affine maps, Newton for radial ones.

use super::Transform;
use crate::error::Result;
use crate::landmarks::Point;

/// Closed-form inverse (affine and compositions of affine maps).
pub fn inverse(_t: &Transform) -> Result<Transform> {
    todo!()
}

/// Newton inversion of one point.
pub fn invert_point(_t: &Transform, _q: Point) -> Result<Point> {
    todo!()
}
