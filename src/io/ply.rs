//! PLY meshes (binary little endian and ASCII). To be written.
