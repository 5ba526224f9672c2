//! A generated real-scale PLY: shared by `tests/ply.rs` and `benches/ply_load.rs`.

/// `n x n` quads, `int object_id` = row (if `ids`), vertex colours after the position.
pub fn grid_bytes(n: usize, ids: bool) -> Vec<u8> {
    let nv = (n + 1) * (n + 1);
    let head = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {nv}\nproperty float x\n\
property float y\nproperty float z\nproperty uchar red\nproperty uchar green\n\
property uchar blue\nelement face {}\nproperty list uchar int vertex_indices\n\
{}end_header\n",
        n * n,
        if ids { "property int object_id\n" } else { "" }
    );
    let mut b = Vec::with_capacity(head.len() + nv * 15 + n * n * 21);
    b.extend_from_slice(head.as_bytes());
    for j in 0..=n {
        for i in 0..=n {
            for c in [i as f32 * 0.01, j as f32 * 0.01, 0.5] {
                b.extend_from_slice(&c.to_le_bytes());
            }
            b.extend_from_slice(&[10, 20, 30]);
        }
    }
    for j in 0..n {
        for i in 0..n {
            let v = (j * (n + 1) + i) as i32;
            let w = v + (n + 1) as i32;
            b.push(4);
            for k in [v, v + 1, w + 1, w] {
                b.extend_from_slice(&k.to_le_bytes());
            }
            if ids {
                b.extend_from_slice(&(j as i32).to_le_bytes());
            }
        }
    }
    b
}
