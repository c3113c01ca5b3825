//! Per-image cost of the covariance operations against the number of keyframes (in progress).
