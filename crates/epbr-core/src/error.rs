//! Typed errors of the core crate.

use std::path::PathBuf;

/// Everything that can go wrong reading or compositing a scene.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// A glTF file that cannot be read: not glTF, a missing buffer or image, an accessor out
    /// of range, an undecodable image, or an extension it requires that epbr does not read.
    #[error("{path}: {message}")]
    Gltf {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A file is not a readable EXR (not EXR at all, truncated, or corrupt).
    #[error("{path}: not a readable EXR file: {message}")]
    Exr {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// A channel file has the wrong channel layout.
    #[error("{path}: {message}")]
    ChannelLayout {
        /// The file.
        path: PathBuf,
        /// What is wrong (e.g. "2 channels (R, G) where RGB is expected").
        message: String,
    },
    /// Channel images of different sizes.
    #[error("{path}: image is {width}x{height}, but {reference} is {expected_width}x{expected_height}")]
    SizeMismatch {
        /// The file with the odd size.
        path: PathBuf,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The file that set the expected size.
        reference: String,
        /// Expected width.
        expected_width: usize,
        /// Expected height.
        expected_height: usize,
    },
    /// The header claims more pixels than allowed; refused before allocating.
    #[error("{path}: {width}x{height} is {pixels} pixels, more than the limit of {max} (raise the pixel limit to accept it)")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Claimed width.
        width: usize,
        /// Claimed height.
        height: usize,
        /// width·height.
        pixels: u64,
        /// The limit.
        max: u64,
    },
    /// The header's channels hold more values than the pixel limit allows (every channel
    /// is decoded); refused before decoding.
    #[error("{path}: {channels} channels of {width}x{height} are {samples} values, more than the limit of {max} (16 a pixel at the pixel limit; raise the pixel limit to accept it)")]
    TooMuchData {
        /// The file.
        path: PathBuf,
        /// Channels in the file.
        channels: usize,
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// channels·width·height.
        samples: u64,
        /// The limit.
        max: u64,
    },
    /// `camera.json` is missing fields or malformed.
    #[error("{path}: malformed camera description: {message}")]
    Camera {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// `environment.json` (the probe's description) is missing fields or malformed.
    #[error("{path}: malformed probe description: {message}")]
    Probe {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Two files (or layers, or view layers) could each be one channel: nothing is
    /// picked in silence.
    #[error("{path}: {what}")]
    Ambiguous {
        /// The folder or file.
        path: PathBuf,
        /// What is ambiguous, naming the candidates.
        what: String,
    },
    /// A required channel has no file.
    #[error("{dir}: no '{channel}' channel (looked for {candidates})")]
    MissingChannel {
        /// The folder.
        dir: PathBuf,
        /// Channel name.
        channel: &'static str,
        /// File names tried.
        candidates: String,
    },
    /// Non-finite input values where strict mode forbids them.
    #[error("{path}: {count} NaN/Inf values (strict mode refuses them)")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// How many values.
        count: u64,
    },
    /// Values outside a channel's range where strict mode forbids clamping them.
    #[error("{path}: {count} {channel} values outside the channel's range (strict mode refuses them)")]
    OutOfRange {
        /// The folder or file.
        path: PathBuf,
        /// The channel.
        channel: &'static str,
        /// How many values.
        count: u64,
    },
    /// A setting is out of range.
    #[error("invalid setting: {0}")]
    InvalidSetting(String),
    /// Writing an output image failed.
    #[error("{path}: cannot write image: {message}")]
    Write {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// Result with the core [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
