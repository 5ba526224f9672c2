//! Publication of snapshots: the publish stage writes each snapshot into the output
//! folder (`materials.json`, `albedo.ply`, `materials.glb`, `mitsuba/`; each file
//! atomically, [`crate::io::atomic`]) and then hands it to the in-process subscribers.
//! [`Publisher`] owns the folder and the subscriber list (one owner, the publish thread).
//! `metrics.json` (timings, counts) is written by the pipeline at the end of a run.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use super::metrics::Timings;
use crate::export::write_exports;
use crate::io::published::write_materials;
use crate::snapshot::MaterialSnapshot;
use crate::{Error, Result};

/// Writes every file of a snapshot into `dir`: `materials.json` and `albedo.ply`
/// ([`crate::io::published`]), then `materials.glb` and `mitsuba/` ([`crate::export`]).
pub fn write_snapshot(dir: &Path, snap: &MaterialSnapshot) -> Result<()> {
    write_materials(dir, snap)?;
    write_exports(dir, &snap.into())
}

/// Owner of the output folder and of the subscriber list: writes each snapshot and hands
/// it on. Meant to live on one thread (the pipeline's publish stage).
pub struct Publisher {
    dir: PathBuf,
    subscribers: Vec<Sender<Arc<MaterialSnapshot>>>,
    published: u64,
}

impl Publisher {
    /// A publisher into folder `dir` (created if missing) for `subscribers`.
    pub fn new(dir: &Path, subscribers: Vec<Sender<Arc<MaterialSnapshot>>>) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(Publisher {
            dir: dir.to_path_buf(),
            subscribers,
            published: 0,
        })
    }

    /// Writes `snap` to disk, then sends it to every subscriber. Subscribers that hung up
    /// are forgotten (their receiver was dropped); the channels are unbounded because
    /// snapshots are few (one per `publish_every` frames), so a slow subscriber never
    /// blocks the pipeline.
    pub fn publish(&mut self, snap: &Arc<MaterialSnapshot>) -> Result<()> {
        write_snapshot(&self.dir, snap)?;
        self.subscribers.retain(|s| s.send(snap.clone()).is_ok());
        self.published += 1;
        Ok(())
    }

    /// Snapshots published so far.
    pub fn published(&self) -> u64 {
        self.published
    }
}

/// A new subscription: the sender goes to a [`Publisher`], the receiver to the subscriber.
pub fn subscription() -> (Sender<Arc<MaterialSnapshot>>, Receiver<Arc<MaterialSnapshot>>) {
    crossbeam_channel::unbounded()
}

pub(super) struct Published {
    /// Time to write each snapshot.
    pub(super) times: Timings,
    /// Per integrated frame: its arrival to its first snapshot on disk.
    pub(super) to_snapshot: Timings,
    pub(super) last: Option<Arc<MaterialSnapshot>>,
    /// The last frame's arrival to the last snapshot on disk (the final one).
    pub(super) last_frame_to_snapshot: Option<std::time::Duration>,
}

pub(super) fn publish_stage(
    publisher: &mut Publisher,
    rx: Receiver<(Arc<MaterialSnapshot>, Vec<Instant>)>,
    shared: &super::stages::Shared,
) -> Result<Published> {
    let mut times = Timings::default();
    let mut to_snapshot = Timings::default();
    let mut last = None;
    let (mut latest_arrival, mut last_done): (Option<Instant>, Option<Instant>) = (None, None);
    let mut first_err = None;
    for (snap, arrivals) in rx {
        let t = Instant::now();
        match publisher.publish(&snap) {
            Ok(()) => {
                let done = Instant::now();
                times.push(done - t);
                shared.set_publish_time(done - t);
                latest_arrival = latest_arrival.max(arrivals.iter().max().copied());
                last_done = Some(done);
                to_snapshot.extend(arrivals.iter().map(|a| done - *a));
            }
            Err(e) => {
                log::error!("snapshot {} not published: {e}", snap.version);
                first_err.get_or_insert(e);
            }
        }
        last = Some(snap);
    }
    match first_err {
        Some(e) => Err(e),
        None => Ok(Published {
            times,
            to_snapshot,
            last,
            last_frame_to_snapshot: latest_arrival
                .zip(last_done)
                .map(|(a, d)| d.saturating_duration_since(a)),
        }),
    }
}
