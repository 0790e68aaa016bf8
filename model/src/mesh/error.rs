//! Errors of mesh import and preparation.

use std::path::PathBuf;

/// Why a mesh could not be imported or prepared. Every variant carries enough context for a
/// technical artist to find the problem in the file.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file could not be read at all.
    // The reason is in the message and deliberately not the error's `source`: callers that
    // print the chain (anyhow) would say it twice, and those that print the message alone
    // (the plugin, the demo) would lose it.
    #[error("cannot read {path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        reason: std::io::Error,
    },
    /// The extension is not one of the supported formats.
    #[error("unsupported mesh format {extension:?} (expected .obj, .gltf or .glb)")]
    UnsupportedFormat {
        /// The extension found, lower-cased.
        extension: String,
    },
    /// The OBJ parser rejected the file.
    #[error("malformed OBJ: {0}")]
    Obj(String),
    /// The glTF parser rejected the file.
    #[error("malformed glTF: {0}")]
    Gltf(String),
    /// The file has a glTF name but is neither binary glTF nor glTF's JSON.
    #[error("not a glTF file (it starts with {start:?}; glTF is JSON or binary starting \"glTF\")")]
    NotGltf {
        /// The file's first characters, as text.
        start: String,
    },
    /// The mesh has no depth (or no width): a card or a line, not a character.
    #[error(
        "the mesh is flat (its thinnest side is {ratio:.1e} of its largest): a card or a line, not a character with depth"
    )]
    Flat {
        /// Extent of the bounding box in the canonical frame.
        extent: [f64; 3],
        /// The thinnest side over the largest.
        ratio: f64,
    },
    /// A buffer, view or accessor claims more data than the file holds.
    #[error("glTF {what} claims {claimed} bytes but only {available} are present")]
    Truncated {
        /// Which object (e.g. "accessor 3").
        what: String,
        /// Bytes the file claims.
        claimed: u64,
        /// Bytes actually there.
        available: u64,
    },
    /// There are no triangles to animate.
    #[error("the mesh has no triangles{detail}")]
    Empty {
        /// Extra context, e.g. "(3 line primitives ignored)".
        detail: String,
    },
    /// A vertex position is NaN or infinite.
    #[error("vertex {index} has a non-finite position {position:?}")]
    NonFinite {
        /// Index into the imported vertex buffer.
        index: usize,
        /// The offending value.
        position: [f64; 3],
    },
    /// A triangle names a vertex that does not exist.
    #[error("triangle {triangle} refers to vertex {index}, but there are only {count} vertices")]
    IndexOutOfRange {
        /// The triangle.
        triangle: usize,
        /// The bad index.
        index: u64,
        /// Number of vertices.
        count: usize,
    },
    /// The mesh's extent is zero or not representable.
    #[error("the mesh has a degenerate bounding box (extent {extent:?})")]
    DegenerateExtent {
        /// Extent of the bounding box.
        extent: [f64; 3],
    },
    /// After removing degenerate triangles nothing usable is left.
    #[error("all {0} triangles are degenerate (zero area)")]
    AllDegenerate(usize),
    /// The sparse factorisation failed (the operator was not positive definite).
    #[error("the Poisson system could not be factorised: {0}")]
    Factorisation(String),
    /// An option was out of its valid range.
    #[error("invalid option: {0}")]
    InvalidOption(String),
}
