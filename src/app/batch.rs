//! Many captures at once (the only command that runs several pipelines together, on threads
//! of its own): a manifest of sequences replayed `jobs` at a time on one machine
//! (`matfusion batch`), each into its own folder, atomically; a sequence that fails is
//! recorded with its reason and the others go on; a sequence whose inputs and options are
//! unchanged since a finished run (the same content hash) is not run again.
//!
//! **Manifest**: JSON (an array of entries, or `{"sequences": [...]}`) or CSV (a header
//! naming the columns). An entry has a `sequence` folder and optionally a `mesh`, a `seed`
//! (default 1), a `budget` (`full`, the default; `realtime`; `thorough`), `frames` (only the
//! first N) and a `name` (the output folder's name; default the sequence folder's name, with
//! `-2`, `-3`, ... when names repeat). Relative paths are relative to the manifest's folder.
//!
//! **Outputs**: `OUT/NAME/` holds what `replay` writes and `batch_entry.json` (the entry, its
//! content hash, the matfusion version). A run writes into `OUT/.partial/NAME.PID/` (PID
//! the process's id) and renames it into place only when it succeeded, so `OUT/NAME/` is
//! always a finished run; partial folders of processes that are gone are removed when
//! their entry runs again.
//! `OUT/batch.json` and `OUT/batch.csv` summarise every entry; each entry's line is also
//! recorded in `OUT/.rows/NAME.json` when it ends, so that entries run elsewhere (one per
//! task of a Ray cluster, `scripts/ray/`, each `matfusion batch --only NAME`) are summarised
//! by [`summarize`] as a local batch is.
//!
//! **Determinism**: each replay is a replay like any other (offline, keyed by its seed), so a
//! sequence's materials do not depend on `jobs`, on the threads each job gets or on the
//! order the jobs finish.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::io::atomic::write_atomic;
use crate::pipeline::{Budget, PipelineOptions};
use crate::{Error, Result};

/// One sequence of a manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchEntry {
    /// The sequence folder.
    pub sequence: PathBuf,
    /// The mesh (default `SEQUENCE/mesh.ply`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<PathBuf>,
    /// Seed of the estimate.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// `full`, `realtime` or `thorough`.
    #[serde(default = "default_budget")]
    pub budget: String,
    /// Only the first N frames.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<usize>,
    /// The output folder's name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
}

fn default_seed() -> u64 {
    1
}

fn default_budget() -> String {
    "full".into()
}

/// Reads a manifest (JSON or CSV, by content: JSON starts with `[` or `{`). Relative paths
/// become relative to the manifest's folder; every entry gets a unique `name`. Errors name
/// the file and, for CSV, the line.
pub fn read_manifest(path: &Path) -> Result<Vec<BatchEntry>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let bad = |reason: String| Error::Invalid(format!("{}: {reason}", path.display()));
    let trimmed = text.trim_start();
    let mut entries = if trimmed.starts_with('[') || trimmed.starts_with('{') {
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let list = match &v {
            serde_json::Value::Array(a) => a.clone(),
            serde_json::Value::Object(o) => match o.get("sequences") {
                Some(serde_json::Value::Array(a)) => a.clone(),
                _ => return Err(bad("expected an array of entries or {\"sequences\": [...]}".into())),
            },
            _ => return Err(bad("expected an array of entries".into())),
        };
        list.into_iter()
            .enumerate()
            .map(|(i, e)| serde_json::from_value::<BatchEntry>(e).map_err(|err| bad(format!("entry {}: {err}", i + 1))))
            .collect::<Result<Vec<_>>>()?
    } else {
        read_csv(&text).map_err(bad)?
    };
    if entries.is_empty() {
        return Err(bad("no sequences".into()));
    }
    let base = path.parent().unwrap_or(Path::new("."));
    let mut used: BTreeMap<String, usize> = BTreeMap::new();
    for (i, e) in entries.iter_mut().enumerate() {
        if let Err(why) = e.budget.parse::<Budget>() {
            return Err(bad(format!("entry {}: {why}", i + 1)));
        }
        if e.sequence.is_relative() {
            e.sequence = base.join(&e.sequence);
        }
        if let Some(m) = &mut e.mesh {
            if m.is_relative() {
                *m = base.join(&*m);
            }
        }
        let stem = e.name.clone().unwrap_or_else(|| {
            e.sequence
                .file_name()
                .map_or_else(|| format!("sequence{}", i + 1), |n| n.to_string_lossy().into_owned())
        });
        if stem.is_empty() || stem.starts_with('.') || stem.contains(['/', '\\']) {
            return Err(bad(format!("entry {}: {stem:?} cannot name an output folder", i + 1)));
        }
        let n = used.entry(stem.clone()).or_default();
        *n += 1;
        e.name = Some(if *n == 1 { stem } else { format!("{stem}-{n}") });
    }
    Ok(entries)
}

fn read_csv(text: &str) -> std::result::Result<Vec<BatchEntry>, String> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err("empty".into());
    };
    let cols: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
    if !cols.iter().any(|c| c == "sequence") {
        return Err("the CSV header has no `sequence` column".into());
    }
    let mut out = Vec::new();
    for (k, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != cols.len() {
            return Err(format!(
                "line {}: {} cells for {} columns",
                k + 1,
                cells.len(),
                cols.len()
            ));
        }
        let mut obj = serde_json::Map::new();
        for (c, v) in cols.iter().zip(cells) {
            if v.is_empty() {
                continue;
            }
            let value = match c.as_str() {
                "seed" | "frames" => serde_json::Value::from(
                    v.parse::<u64>()
                        .map_err(|_| format!("line {}: {c} {v:?} is not a whole number", k + 1))?,
                ),
                _ => serde_json::Value::from(v),
            };
            obj.insert(c.clone(), value);
        }
        out.push(serde_json::from_value(obj.into()).map_err(|e| format!("line {}: {e}", k + 1))?);
    }
    Ok(out)
}

/// How an entry ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EntryStatus {
    /// Replayed now.
    Done,
    /// A finished run with the same content hash was already there.
    Reused,
    /// It failed; see the reason.
    Failed,
}

/// One entry's line of `batch.json` / `batch.csv`, also recorded on its own in
/// `OUT/.rows/NAME.json` when the entry ends (what [`summarize`] reads).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BatchRow {
    /// The output folder's name.
    pub name: String,
    /// The sequence folder.
    pub sequence: String,
    /// How it ended.
    pub status: EntryStatus,
    /// Why it failed (empty otherwise).
    pub reason: String,
    /// Frames read, used, skipped.
    pub frames_in: u64,
    /// Frames integrated.
    pub frames_used: u64,
    /// Frames skipped (bad files, bad poses, ...), a warning when not 0.
    pub frames_skipped: u64,
    /// Warnings: the mesh had no object ids, frames were skipped.
    pub warnings: String,
    /// Wall time of the replay (0 when reused), seconds.
    pub wall_s: f64,
    /// When the entry's processing began, seconds since the Unix epoch.
    pub started_unix: f64,
    /// With a `truth/materials.json`: errors of the materials ([`crate::app::bench::MaterialErrors`]).
    pub albedo_error: Option<f64>,
    /// Mean roughness error of the glossy objects.
    pub roughness_error: Option<f64>,
    /// Mean specular error of the glossy objects.
    pub specular_error: Option<f64>,
    /// The content hash of the inputs and options (hex).
    pub hash: String,
}

impl BatchRow {
    /// The line of entry `e` (output folder `name`) before anything is known of its run:
    /// failed, no reason yet, nothing counted; begun at `started_unix`.
    fn failed(name: String, e: &BatchEntry, started_unix: f64) -> Self {
        BatchRow {
            name,
            sequence: e.sequence.display().to_string(),
            status: EntryStatus::Failed,
            reason: String::new(),
            frames_in: 0,
            frames_used: 0,
            frames_skipped: 0,
            warnings: String::new(),
            wall_s: 0.0,
            started_unix,
            albedo_error: None,
            roughness_error: None,
            specular_error: None,
            hash: String::new(),
        }
    }
}

/// The content hash of an entry: its options, the matfusion version, and the bytes of every
/// file of the sequence folder (paths in sorted order, `truth/` and `holdout/` left out: the
/// estimator never reads them) and of the mesh. FNV-1a, 64 bits.
pub fn entry_hash(e: &BatchEntry) -> Result<u64> {
    let mut h = Fnv::new();
    let opts = serde_json::json!({
        "seed": e.seed, "budget": e.budget, "frames": e.frames, "version": env!("CARGO_PKG_VERSION"),
    });
    h.write(opts.to_string().as_bytes());
    let mut files = Vec::new();
    collect_files(&e.sequence, &e.sequence, &mut files)?;
    files.sort();
    if let Some(m) = &e.mesh {
        files.push(m.clone());
    }
    for f in files {
        h.write(f.strip_prefix(&e.sequence).unwrap_or(&f).to_string_lossy().as_bytes());
        h.write(&std::fs::read(&f).map_err(|err| Error::io(&f, err))?);
    }
    Ok(h.0)
}

fn collect_files(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) -> Result<()> {
    let rd = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for ent in rd {
        let ent = ent.map_err(|e| Error::io(dir, e))?;
        let p = ent.path();
        let rel = p.strip_prefix(root).unwrap_or(&p);
        if rel.starts_with("truth") || rel.starts_with("holdout") {
            continue;
        }
        if p.is_dir() {
            collect_files(root, &p, out)?;
        } else {
            out.push(p);
        }
    }
    Ok(())
}

struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
        // The length, so that concatenations of different splits hash apart.
        for b in (bytes.len() as u64).to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

/// What `batch.json` holds.
#[derive(Clone, Debug, Serialize)]
pub struct BatchSummary {
    /// Concurrent replays.
    pub jobs: usize,
    /// rayon threads per replay.
    pub threads_per_job: usize,
    /// Wall time of the whole batch, seconds.
    pub wall_s: f64,
    /// Entries replayed now, reused, failed.
    pub done: usize,
    /// Entries whose finished run was reused.
    pub reused: usize,
    /// Entries that failed.
    pub failed: usize,
    /// Per entry, in manifest order.
    pub entries: Vec<BatchRow>,
}

/// Runs `entries` into `out`, `jobs` at a time (each replay with `cores / jobs` rayon
/// threads, at least 1; `cores` default the machine's), calling `progress` as each entry
/// ends; writes `batch.json` and `batch.csv`. Fails only when `out` cannot be written;
/// entries that fail are recorded.
pub fn run_batch(
    entries: &[BatchEntry],
    out: &Path,
    jobs: usize,
    cores: Option<usize>,
    progress: &(dyn Fn(&BatchRow) + Sync),
) -> Result<BatchSummary> {
    let start = Instant::now();
    let (rows, jobs, threads) = run_entries(entries, out, jobs, cores, progress)?;
    write_summary(out, rows, jobs, threads, start.elapsed().as_secs_f64())
}

/// Runs `entries` into `out` as [`run_batch`] does, without writing the summary (another
/// runner, such as a task of a cluster, ran them: [`summarize`] writes it from the rows each
/// entry recorded). Returns the rows in order, the jobs and the threads per job.
pub fn run_entries(
    entries: &[BatchEntry],
    out: &Path,
    jobs: usize,
    cores: Option<usize>,
    progress: &(dyn Fn(&BatchRow) + Sync),
) -> Result<(Vec<BatchRow>, usize, usize)> {
    std::fs::create_dir_all(out.join(".partial")).map_err(|e| Error::io(out, e))?;
    std::fs::create_dir_all(out.join(ROWS)).map_err(|e| Error::io(out, e))?;
    let jobs = jobs.clamp(1, entries.len().max(1));
    let cores = cores.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let threads = (cores / jobs).max(1);
    let next = AtomicUsize::new(0);
    let rows: Mutex<Vec<Option<BatchRow>>> = Mutex::new(vec![None; entries.len()]);
    let record_error: Mutex<Option<Error>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(e) = entries.get(i) else { break };
                let row = run_entry(e, out, threads);
                if let Err(err) = record_row(out, &row) {
                    if let Ok(mut r) = record_error.lock() {
                        r.get_or_insert(err);
                    }
                }
                progress(&row);
                if let Ok(mut r) = rows.lock() {
                    r[i] = Some(row);
                }
            });
        }
    });
    if let Some(err) = record_error.into_inner().ok().flatten() {
        return Err(err);
    }
    let rows = rows
        .into_inner()
        .map_err(|_| Error::Invalid("batch: a job panicked while recording".into()))?
        .into_iter()
        .flatten()
        .collect();
    Ok((rows, jobs, threads))
}

/// The folder of `OUT` where each entry's row is recorded when it ends.
const ROWS: &str = ".rows";

/// Records `row` in `OUT/.rows/NAME.json`.
fn record_row(out: &Path, row: &BatchRow) -> Result<()> {
    let text = serde_json::to_string_pretty(row).map_err(|e| Error::Invalid(format!("batch row: {e}")))? + "\n";
    write_atomic(&out.join(ROWS).join(format!("{}.json", row.name)), text.as_bytes())
}

/// Writes `batch.json` and `batch.csv` from the rows the entries recorded in `OUT/.rows/`
/// (by whatever ran them), in manifest order, running nothing. An entry without a row is
/// recorded failed ("no result recorded"); `jobs` and `threads_per_job` are the runner's,
/// the wall time is the span from the first entry's start to the last one's end.
pub fn summarize(entries: &[BatchEntry], out: &Path, jobs: usize, threads_per_job: usize) -> Result<BatchSummary> {
    let mut rows = Vec::with_capacity(entries.len());
    for e in entries {
        let name = e.name.clone().unwrap_or_else(|| "sequence".into());
        let path = out.join(ROWS).join(format!("{name}.json"));
        let row = match std::fs::read(&path) {
            Ok(bytes) => serde_json::from_slice::<BatchRow>(&bytes)
                .map_err(|err| Error::Invalid(format!("{}: {err}", path.display())))?,
            Err(_) => BatchRow {
                reason: "no result recorded".into(),
                ..BatchRow::failed(name, e, 0.0)
            },
        };
        rows.push(row);
    }
    let timed: Vec<&BatchRow> = rows.iter().filter(|r| r.started_unix > 0.0).collect();
    let first = timed.iter().map(|r| r.started_unix).fold(f64::INFINITY, f64::min);
    let last = timed
        .iter()
        .map(|r| r.started_unix + r.wall_s)
        .fold(f64::NEG_INFINITY, f64::max);
    let wall = if timed.is_empty() { 0.0 } else { last - first };
    write_summary(out, rows, jobs, threads_per_job, wall)
}

/// Writes `batch.json` and `batch.csv` of `rows`.
fn write_summary(out: &Path, entries: Vec<BatchRow>, jobs: usize, threads: usize, wall_s: f64) -> Result<BatchSummary> {
    let count = |st: EntryStatus| entries.iter().filter(|r| r.status == st).count();
    let summary = BatchSummary {
        jobs,
        threads_per_job: threads,
        wall_s,
        done: count(EntryStatus::Done),
        reused: count(EntryStatus::Reused),
        failed: count(EntryStatus::Failed),
        entries,
    };
    let text = serde_json::to_string_pretty(&summary).map_err(|e| Error::Invalid(format!("batch.json: {e}")))? + "\n";
    write_atomic(&out.join("batch.json"), text.as_bytes())?;
    crate::app::bench::write_csv(&out.join("batch.csv"), &summary.entries)?;
    Ok(summary)
}

/// One entry: reused when its finished run has the same hash, else replayed into
/// `.partial/NAME.PID` and renamed into place.
fn run_entry(e: &BatchEntry, out: &Path, threads: usize) -> BatchRow {
    let name = e.name.clone().unwrap_or_else(|| "sequence".into());
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let mut row = BatchRow::failed(name.clone(), e, started);
    let hash = match entry_hash(e) {
        Ok(h) => format!("{h:016x}"),
        Err(err) => {
            row.reason = err.to_string();
            return row;
        }
    };
    row.hash = hash.clone();
    let dest = out.join(&name);
    if let Some(prev) = finished_hash(&dest) {
        if prev == hash {
            row.status = EntryStatus::Reused;
            fill_from_outputs(&mut row, e, &dest);
            return row;
        }
    }
    // A folder of this process's own: a run of the same entry that a lost worker left
    // behind may still be writing its own (until it is killed with its worker).
    remove_stale_partials(out, &name);
    let partial = out.join(".partial").join(format!("{name}.{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&partial);
    let t = Instant::now();
    let budget = e.budget.parse::<Budget>().unwrap_or_default();
    let opts = PipelineOptions {
        seed: e.seed,
        max_frames: e.frames,
        threads: Some(threads),
        ..PipelineOptions::preset(budget)
    };
    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        crate::app::replay::replay(&e.sequence, &partial, e.mesh.as_deref(), opts)
    }));
    row.wall_s = t.elapsed().as_secs_f64();
    let finished = match result {
        Ok(Ok(_)) => write_entry(&partial, e, &hash).and_then(|()| {
            let _ = std::fs::remove_dir_all(&dest);
            std::fs::rename(&partial, &dest).map_err(|err| Error::io(&dest, err))
        }),
        Ok(Err(err)) => Err(err),
        Err(_) => Err(Error::Invalid("the replay panicked".into())),
    };
    match finished {
        Ok(()) => {
            row.status = EntryStatus::Done;
            fill_from_outputs(&mut row, e, &dest);
        }
        Err(err) => {
            row.reason = err.to_string();
            let _ = std::fs::remove_dir_all(&partial);
        }
    }
    // Again at the end: a lost run that was still dying when this one began.
    remove_stale_partials(out, &name);
    row
}

/// True when process `pid` has ended (no `/proc/PID`, or a zombie not yet reaped).
fn process_gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        // The state follows the parenthesised command name, which may hold spaces.
        Ok(stat) => stat
            .rsplit_once(')')
            .is_some_and(|(_, rest)| rest.trim_start().starts_with('Z')),
        Err(_) => true,
    }
}

/// Removes `OUT/.partial/NAME.PID` folders of processes that no longer run (on Linux, by
/// `/proc`; elsewhere those of this process only).
fn remove_stale_partials(out: &Path, name: &str) {
    let Ok(rd) = std::fs::read_dir(out.join(".partial")) else {
        return;
    };
    let proc_fs = Path::new("/proc/self").exists();
    for ent in rd.flatten() {
        let file = ent.file_name();
        let Some(pid) = file
            .to_str()
            .and_then(|f| f.strip_prefix(name))
            .and_then(|f| f.strip_prefix('.'))
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        let gone = if proc_fs {
            process_gone(pid)
        } else {
            pid == std::process::id()
        };
        if gone {
            let _ = std::fs::remove_dir_all(ent.path());
        }
    }
}

fn write_entry(dir: &Path, e: &BatchEntry, hash: &str) -> Result<()> {
    let v = serde_json::json!({
        "entry": e, "hash": hash, "matfusion": env!("CARGO_PKG_VERSION"),
    });
    let text = serde_json::to_string_pretty(&v).map_err(|err| Error::Invalid(err.to_string()))? + "\n";
    write_atomic(&dir.join("batch_entry.json"), text.as_bytes())
}

/// The hash recorded in a finished run's folder, if it is one.
fn finished_hash(dir: &Path) -> Option<String> {
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("batch_entry.json")).ok()?).ok()?;
    v["hash"].as_str().map(str::to_string)
}

/// Frame counts from the run's `metrics.json`, errors against the sequence's truth.
fn fill_from_outputs(row: &mut BatchRow, e: &BatchEntry, dir: &Path) {
    let read = |p: PathBuf| -> Option<serde_json::Value> { serde_json::from_slice(&std::fs::read(p).ok()?).ok() };
    let mut warnings = Vec::new();
    if let Some(m) = read(dir.join("metrics.json")) {
        let f = &m["frames"];
        row.frames_in = f["frames_in"].as_u64().unwrap_or(0);
        row.frames_used = f["used"].as_u64().unwrap_or(0);
        row.frames_skipped = f["skipped"].as_u64().unwrap_or(0);
        if row.frames_skipped > 0 {
            warnings.push(format!("{} frames skipped", row.frames_skipped));
        }
    }
    if let (Some(truth), Some(est)) = (
        read(e.sequence.join("truth/materials.json")),
        read(dir.join("materials.json")),
    ) {
        if let Ok(objects) = serde_json::from_value::<Vec<crate::snapshot::ObjectEstimate>>(est["objects"].clone()) {
            let m = crate::app::bench::material_errors(&objects, &truth);
            row.albedo_error = Some(m.albedo_rel);
            row.roughness_error = Some(m.roughness);
            row.specular_error = Some(m.specular);
        }
    }
    row.warnings = warnings.join("; ");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_that_is_gone_is_told_from_one_that_runs() {
        assert!(!process_gone(std::process::id()), "this process runs");
        let mut child = std::process::Command::new("true").spawn().expect("spawn true");
        let pid = child.id();
        child.wait().expect("wait");
        assert!(process_gone(pid), "a reaped child is gone");
        assert!(process_gone(u32::MAX - 1), "no such pid");
    }

    #[test]
    fn stale_partials_of_gone_processes_are_removed_and_live_ones_kept() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let p = tmp.path().join(".partial");
        let mine = p.join(format!("a.{}", std::process::id()));
        let gone = p.join(format!("a.{}", u32::MAX - 1));
        let other = p.join(format!("ab.{}", u32::MAX - 1));
        for d in [&mine, &gone, &other] {
            std::fs::create_dir_all(d).expect("mkdir");
        }
        remove_stale_partials(tmp.path(), "a");
        assert!(mine.exists() && !gone.exists(), "only the gone process's folder of a");
        assert!(other.exists(), "another entry's folder is not touched");
    }
}
