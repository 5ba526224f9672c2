//! The scale runs: the same estimator over the same frames on the mesh subdivided to 10k ..
//! 1M+ faces, the frames cycled to thousands: time per frame and resident memory as a run
//! goes on, per mesh size.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::plot::draw_scale;
use super::write_csv;
use crate::frame::Frame;
use crate::io::atomic::write_atomic;
use crate::io::load_mesh;
use crate::io::sequence::{open_sequence, FrameInfo, SequenceReader};
use crate::mesh::Mesh;
use crate::pipeline::{Budget, Pipeline, PipelineOptions};
use crate::{Error, Result};

/// A sequence's frames cycled to `len` frames (frame `i` is frame `i mod n` of the inner
/// sequence, with index `i` and timestamp `i / fps`): a long capture from a short one.
pub struct Cycled {
    inner: Box<dyn SequenceReader>,
    frames: Vec<FrameInfo>,
}

impl Cycled {
    /// `inner` cycled to `len` frames.
    pub fn new(inner: Box<dyn SequenceReader>, len: usize) -> Self {
        let n = inner.len().max(1);
        let fps = inner.fps().max(1e-3);
        let frames = (0..len)
            .filter_map(|i| {
                inner.frame_info(i % n).map(|f| FrameInfo {
                    index: i as u64,
                    source_index: i as u64,
                    timestamp: i as f64 / fps,
                    ..f.clone()
                })
            })
            .collect();
        Cycled { inner, frames }
    }

    fn fix(&self, i: usize, f: Result<Frame>) -> Result<Frame> {
        f.map(|mut f| {
            f.index = i as u64;
            f.timestamp = self.frames[i].timestamp;
            f
        })
    }
}

impl SequenceReader for Cycled {
    fn layout(&self) -> crate::io::sequence::Layout {
        self.inner.layout()
    }
    fn root(&self) -> &Path {
        self.inner.root()
    }
    fn len(&self) -> usize {
        self.frames.len()
    }
    fn intrinsics(&self) -> crate::camera::Intrinsics {
        self.inner.intrinsics()
    }
    fn depth_intrinsics(&self) -> Option<crate::camera::Intrinsics> {
        self.inner.depth_intrinsics()
    }
    fn fps(&self) -> f64 {
        self.inner.fps()
    }
    fn frame_info(&self, i: usize) -> Option<&FrameInfo> {
        self.frames.get(i)
    }
    fn read_frame(&self, i: usize) -> Result<Frame> {
        if i >= self.frames.len() {
            return Err(Error::Invalid(format!("frame {i} out of range")));
        }
        self.fix(i, self.inner.read_frame(i % self.inner.len().max(1)))
    }
    fn read_frame_rows(&self, i: usize, rows: &[u32]) -> Result<Frame> {
        if i >= self.frames.len() {
            return Err(Error::Invalid(format!("frame {i} out of range")));
        }
        self.fix(i, self.inner.read_frame_rows(i % self.inner.len().max(1), rows))
    }
    fn diagnostics(&self) -> &crate::io::sequence::SequenceDiagnostics {
        self.inner.diagnostics()
    }
}

/// `mesh` subdivided to at least `min_faces` faces ([`Mesh::subdivided`]).
pub fn subdivide(mesh: &Mesh, min_faces: usize) -> Result<Mesh> {
    mesh.subdivided(min_faces).map_err(|e| Error::Invalid(e.to_string()))
}

/// Resident and peak resident memory of this process, MB (Linux; 0 elsewhere).
pub fn memory_mb() -> (f64, f64) {
    let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<f64>().ok())
            .map_or(0.0, |kb| kb / 1024.0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

/// Resets the peak-resident counter (`VmHWM`) of this process (Linux; ignored elsewhere).
fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// A window of a scale run (a row of `scale.csv`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScaleRow {
    /// Faces of the mesh.
    pub faces: usize,
    /// Surface elements of the estimate.
    pub elements: usize,
    /// Frames integrated at the end of the window.
    pub frames: u64,
    /// Mean wall time per frame over the window, ms.
    pub ms_per_frame: f64,
    /// Resident memory at the end of the window, MB.
    pub rss_mb: f64,
}

/// Settings of [`scale`].
#[derive(Clone, Debug)]
pub struct ScaleOptions {
    /// The sequence whose frames are cycled and whose mesh is subdivided.
    pub sequence: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Smallest face count per run (the mesh is subdivided until it has at least this many).
    pub faces: Vec<usize>,
    /// Frames per run.
    pub frames: usize,
    /// Frames per window.
    pub window: u64,
    /// Threads.
    pub threads: Option<usize>,
}

/// Summary of one scale run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ScaleRun {
    /// Faces of the mesh.
    pub faces: usize,
    /// Surface elements.
    pub elements: usize,
    /// Frames used.
    pub frames_used: u64,
    /// Wall time, s.
    pub wall_s: f64,
    /// Per-frame latency p50 / p99, ms.
    pub latency_p50_ms: f64,
    /// Per-frame latency p99, ms.
    pub latency_p99_ms: f64,
    /// Accumulate p50, ms.
    pub accumulate_p50_ms: f64,
    /// Associate p50, ms.
    pub associate_p50_ms: f64,
    /// Solving the final snapshot, ms.
    pub snapshot_ms: f64,
    /// Resident memory after the first window and at the end, MB.
    pub rss_first_mb: f64,
    /// Resident memory at the end, MB.
    pub rss_last_mb: f64,
    /// Peak resident memory of the run, MB.
    pub peak_mb: f64,
}

/// Runs the scale measurement; writes `scale.csv`, `scale_runs.json` and `scale.png`.
pub fn scale(o: &ScaleOptions, progress: &mut dyn FnMut(&ScaleRun)) -> Result<(Vec<ScaleRow>, Vec<ScaleRun>)> {
    std::fs::create_dir_all(&o.out).map_err(|e| Error::io(&o.out, e))?;
    let (base, _) = load_mesh(&o.sequence.join("mesh.ply"))?;
    let mut rows = Vec::new();
    let mut runs = Vec::new();
    for &faces in &o.faces {
        let mesh = subdivide(&base, faces)?;
        let nf = mesh.num_triangles();
        // Per-frame budgets bounded (the real-time preset), one snapshot at the end so that
        // the per-frame timings are not interleaved with snapshot solves (whose cost is
        // reported apart).
        let mut opts = PipelineOptions {
            threads: o.threads,
            ..PipelineOptions::preset(Budget::Realtime)
        };
        opts.budget.publish_every = 0;
        let elements = crate::estimate::SurfaceElements::new(&mesh, &opts.elements).len();
        let seq = Cycled::new(open_sequence(&o.sequence)?, o.frames);
        let dir = o.out.join("runs").join(format!("faces_{nf}"));
        reset_peak_memory();
        let mut replay = Pipeline::replay(Box::new(seq), mesh, &dir, opts);
        let prog = replay.progress();
        let window = o.window.max(1);
        let (report, mine) = std::thread::scope(|s| {
            let run = s.spawn(move || replay.run());
            let mut mine = Vec::new();
            let mut t = Instant::now();
            let mut last = 0u64;
            for p in prog {
                if p.frames_used >= last + window {
                    let now = Instant::now();
                    let ms = (now - t).as_secs_f64() * 1e3 / (p.frames_used - last) as f64;
                    mine.push(ScaleRow {
                        faces: nf,
                        elements,
                        frames: p.frames_used,
                        ms_per_frame: ms,
                        rss_mb: memory_mb().0,
                    });
                    t = now;
                    last = p.frames_used;
                }
            }
            (run.join(), mine)
        });
        let report = report.map_err(|_| Error::Invalid("scale run panicked".into()))??;
        let m = &report.metrics;
        let run = ScaleRun {
            faces: nf,
            elements,
            frames_used: m.frames.used,
            wall_s: m.wall_time_s,
            latency_p50_ms: m.latency_ms.overall.p50,
            latency_p99_ms: m.latency_ms.overall.p99,
            accumulate_p50_ms: m.latency_ms.accumulate.p50,
            associate_p50_ms: m.latency_ms.associate.p50,
            snapshot_ms: m.latency_ms.snapshot.max,
            rss_first_mb: mine.first().map_or(0.0, |r| r.rss_mb),
            rss_last_mb: mine.last().map_or(0.0, |r| r.rss_mb),
            peak_mb: memory_mb().1,
        };
        progress(&run);
        rows.extend(mine);
        runs.push(run);
        drop(report);
        // Written after every run, so that a long sweep stopped half-way keeps what it
        // measured.
        write_csv(&o.out.join("scale.csv"), &rows)?;
        let text = serde_json::to_string_pretty(&runs).map_err(|e| Error::Invalid(e.to_string()))? + "\n";
        write_atomic(&o.out.join("scale_runs.json"), text.as_bytes())?;
        draw_scale(&o.out.join("scale.png"), &rows)?;
    }
    Ok((rows, runs))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cycled_frames_repeat_with_new_indices() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay/sample_room");
        let inner = open_sequence(&root).unwrap();
        let n = inner.len();
        let c = Cycled::new(open_sequence(&root).unwrap(), 2 * n + 3);
        assert_eq!(c.len(), 2 * n + 3);
        let (a, b) = (c.read_frame(1).unwrap(), c.read_frame(n + 1).unwrap());
        assert_eq!((a.index, b.index), (1, n as u64 + 1));
        assert_eq!(a.image, b.image);
        assert_eq!(a.pose, b.pose);
        assert!(b.timestamp > a.timestamp);
        assert!(c.read_frame(2 * n + 3).is_err());
    }

    #[test]
    fn subdivision_keeps_the_surface_and_ids() {
        let m = Mesh::new(
            vec![glam::Vec3::ZERO, glam::Vec3::X, glam::Vec3::Y, glam::Vec3::ONE],
            None,
            vec![[0, 1, 2], [1, 3, 2]],
            Some(vec![4, 7]),
        )
        .unwrap();
        let s = subdivide(&m, 20).unwrap();
        assert_eq!(s.num_triangles(), 32);
        let area = |m: &Mesh| (0..m.num_triangles()).map(|t| m.face_area(t) as f64).sum::<f64>();
        assert!((area(&s) - area(&m)).abs() < 1e-6);
        assert_eq!(s.face_object.iter().filter(|&&i| i == 4).count(), 16);
        // Shared midpoints: 2 triangles -> 4 + 5 + ... vertices, no duplicates.
        assert_eq!(s.positions.len(), 25);
    }
}
