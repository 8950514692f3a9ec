//! Comparison of alignment modes: held-out landmark error, composite sharpness, landmark spread, warp smoothness, and the HTML report.
