//! An RGB-D frame, as capture produces it and every stage reads it.

/// One RGB-D frame as stored and streamed: 8-bit RGB, depth in millimetres (0 = no return),
/// and the manipulated object's visible mask (255 on the object) where there is one.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RgbdFrame {
    pub width: u32,
    pub height: u32,
    pub color: Vec<u8>,
    pub depth_mm: Vec<u16>,
    pub mask: Option<Vec<u8>>,
}

/// One image: its size and its bytes, row-major (`rgb8`: 3 a pixel, `mono8`: 1, `16UC1`: 2,
/// little endian).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}
