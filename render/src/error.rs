//! Errors of the render crate.

/// Everything that can go wrong while setting up or running the renderer.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No wgpu adapter: neither a GPU nor a software rasterizer is installed.
    #[error(
        "no GPU adapter found (tried: {tried}). Install Mesa's software Vulkan driver \
         (lavapipe): `apt-get install -y mesa-vulkan-drivers libvulkan1`, or set WGPU_BACKEND=gl \
         to use the OpenGL fallback"
    )]
    NoAdapter {
        /// Backends and adapters that were tried.
        tried: String,
    },
    /// The adapter refused to create a device.
    #[error("could not create a wgpu device on {adapter}: {reason}")]
    RequestDevice {
        /// Adapter description.
        adapter: String,
        /// wgpu's error, as text (the failure is cached for the process).
        reason: String,
    },
    /// A camera parameter is out of range.
    #[error("invalid camera: {field}: {reason}")]
    InvalidCamera {
        /// The offending field.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// The undistorted render needed to cover the distorted image does not fit the device.
    #[error(
        "camera {camera}: undistorted render of {width}x{height} px exceeds the device limit \
         {limit} (field of view too wide for a pinhole render, or supersampling too high)"
    )]
    RenderTargetTooLarge {
        /// Camera index.
        camera: usize,
        /// Needed width.
        width: u32,
        /// Needed height.
        height: u32,
        /// `max_texture_dimension_2d` of the device.
        limit: u32,
    },
    /// A mesh is malformed.
    #[error("mesh {mesh}: {reason}")]
    InvalidMesh {
        /// Mesh index in the scene.
        mesh: usize,
        /// What is wrong.
        reason: String,
    },
    /// `render` got a different number of poses than there are cameras.
    #[error("render: got {got} camera poses for {expected} cameras")]
    PoseCount {
        /// Number of cameras.
        expected: usize,
        /// Number of poses passed.
        got: usize,
    },
    /// Mapping a readback buffer failed or the device was lost.
    #[error("GPU readback failed: {0}")]
    Readback(String),
    /// Writing an image file failed.
    #[error("writing {path}: {source}")]
    Io {
        /// File being written.
        path: std::path::PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// PNG encoding failed.
    #[error("encoding PNG {path}: {source}")]
    Png {
        /// File being written.
        path: std::path::PathBuf,
        /// The encoder error.
        #[source]
        source: png::EncodingError,
    },
}

#[cfg(test)]
mod tests {
    #[test]
    fn no_adapter_names_the_packages() {
        let e = super::RenderError::NoAdapter {
            tried: "backends VULKAN | GL, 0 adapter(s)".into(),
        };
        assert!(
            e.to_string()
                .contains("apt-get install -y mesa-vulkan-drivers libvulkan1")
        );
    }
}
