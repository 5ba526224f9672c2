//! Load time of a 1M-quad binary little endian PLY (1001 x 1001 vertices, 2M triangles).
//!
//! `matfusion_read_ply` is the crate's reader. The `ply_rs_bw_*` benches read the same file
//! through ply-rs-bw alone (payload only, no mesh assembly) for comparison: with its
//! `PropertyAccess` trait into small structs, and with its generic `DefaultElement` map.

#[path = "../tests/common/ply_grid.rs"]
mod ply_grid;
use ply_grid::grid_bytes;
use std::path::PathBuf;
use std::sync::OnceLock;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{BeginList, DefaultElement, PropertyAccess, PropertyAccessResult};

fn main() {
    divan::main();
}

const N: usize = 1000;

/// The test file, written once per bench run into a temporary folder.
fn grid_file() -> &'static PathBuf {
    static FILE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &FILE
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("grid.ply");
            std::fs::write(&path, grid_bytes(N, true)).unwrap();
            (dir, path)
        })
        .1
}

/// The same grid without `object_id` (the reader then labels connected components).
fn grid_file_no_ids() -> &'static PathBuf {
    static FILE: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &FILE
        .get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("grid_no_ids.ply");
            std::fs::write(&path, grid_bytes(N, false)).unwrap();
            (dir, path)
        })
        .1
}

#[divan::bench(sample_count = 10)]
fn matfusion_read_ply() -> usize {
    let mesh = matfusion::io::ply::read_ply(grid_file()).unwrap();
    mesh.triangles.len()
}

#[divan::bench(sample_count = 10)]
fn matfusion_read_ply_no_ids() -> usize {
    let mesh = matfusion::io::ply::read_ply(grid_file_no_ids()).unwrap();
    mesh.object_ids().len()
}

struct V([f32; 3]);

impl PropertyAccess for V {
    fn new() -> Self {
        V([0.0; 3])
    }
    fn set_float(&mut self, name: &str, v: f32) -> PropertyAccessResult {
        match name {
            "x" => self.0[0] = v,
            "y" => self.0[1] = v,
            "z" => self.0[2] = v,
            _ => return PropertyAccessResult::Ignored,
        }
        PropertyAccessResult::Set
    }
}

#[derive(Default)]
struct F {
    idx: Vec<i32>,
    id: i32,
}

impl PropertyAccess for F {
    fn new() -> Self {
        F::default()
    }
    fn begin_list_int(&mut self, _name: &str, _len: usize) -> BeginList<'_, i32> {
        BeginList::Fill(&mut self.idx)
    }
    fn set_int(&mut self, _name: &str, v: i32) -> PropertyAccessResult {
        self.id = v;
        PropertyAccessResult::Set
    }
}

#[divan::bench(sample_count = 3)]
fn ply_rs_bw_property_access() -> usize {
    let f = std::fs::File::open(grid_file()).unwrap();
    let mut r = Reader::new(std::io::BufReader::new(f));
    let vp = Parser::<V>::new();
    let fp = Parser::<F>::new();
    let header = vp.read_header(&mut r).unwrap();
    let verts = vp
        .read_payload_for_element(&mut r, &header.elements["vertex"], &header)
        .unwrap();
    let faces = fp
        .read_payload_for_element(&mut r, &header.elements["face"], &header)
        .unwrap();
    verts.len() + faces.len()
}

#[divan::bench(sample_count = 2)]
fn ply_rs_bw_default_element() -> usize {
    let mut f = std::io::BufReader::new(std::fs::File::open(grid_file()).unwrap());
    let ply = Parser::<DefaultElement>::new().read_ply(&mut f).unwrap();
    ply.payload["face"].len()
}
