//! The blob format's version, below both the format and the errors that name it.

/// The newest format version this runtime reads and writes: 2 adds the return horizon (the
/// config block's reserved u16 in version 1). A blob without a horizon is written as
/// version 1, byte for byte what earlier runtimes wrote and read.
pub const VERSION: u16 = 2;
