//! Decoding and encoding of frames: EXR (half/float), PNG/JPEG (sRGB, linearised). To be written.
