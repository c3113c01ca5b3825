//! Frames per second of render + readback.
