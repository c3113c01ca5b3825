//! The front end's image type: 8-bit gray, row-major, no padding.

use opencv::boxed_ref::BoxedRef;
use opencv::core::Mat;

use crate::error::FrontendError;

/// 8-bit grayscale image, row-major, no padding (the renderer's and most drivers' layout).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct GrayImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height` intensities.
    pub data: Vec<u8>,
}

impl GrayImage {
    /// An image of constant intensity `value`.
    pub fn filled(width: u32, height: u32, value: u8) -> Self {
        Self {
            width,
            height,
            data: vec![value; (width * height) as usize],
        }
    }

    /// A borrowed OpenCV `CV_8UC1` view of the pixels (no copy).
    ///
    /// # Errors
    /// When `data.len() != width * height`.
    pub fn as_mat(&self) -> Result<BoxedRef<'_, Mat>, FrontendError> {
        if self.data.len() != (self.width as usize) * (self.height as usize) || self.width == 0 {
            return Err(FrontendError::BadImage {
                camera: 0,
                reason: format!(
                    "{} bytes for a {}x{} image",
                    self.data.len(),
                    self.width,
                    self.height
                ),
            });
        }
        Ok(Mat::new_rows_cols_with_data(
            self.height as i32,
            self.width as i32,
            &self.data,
        )?)
    }
}
