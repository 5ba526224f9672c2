//! Solve: snapshots from estimator states, off the per-frame path. It owns what carries
//! from one snapshot to the next (the version counter, the emitters of the last snapshot),
//! sends accumulate its verdicts (objects found diffuse, objects found glossy) and the
//! snapshots on to publish.

use std::collections::BTreeSet;
use std::sync::Arc;
use std::time::Instant;

use crossbeam_channel::{Receiver, Sender};

use super::accumulate::{EstimatorState, HandOff, Verdict};
use super::metrics::Timings;
use super::options::PipelineOptions;
use crate::estimate::{snapshot, solve_unobserved, SurfaceElements};
use crate::mesh::Mesh;
use crate::snapshot::MaterialSnapshot;
use crate::up::UpDirection;
use crate::Rgb;

/// The calling thread's CPU time (`None` where the platform has no per-thread clock).
fn thread_cpu_time() -> Option<std::time::Duration> {
    #[cfg(target_os = "linux")]
    {
        let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
        // SAFETY: `clock_gettime` writes the one `timespec` it is given and nothing else.
        let ok = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } == 0;
        ok.then(|| std::time::Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32))
    }
    #[cfg(not(target_os = "linux"))]
    {
        None
    }
}

pub(super) struct SolveStats {
    pub(super) snapshot: Timings,
    pub(super) superseded: u64,
}

/// The owner of what carries from one snapshot to the next: the version counter and the
/// emitters of the last snapshot.
pub(super) struct Solver<'a> {
    mesh: Arc<Mesh>,
    elements: Arc<SurfaceElements>,
    opts: &'a PipelineOptions,
    emitters: BTreeSet<u32>,
    version: u64,
}

impl<'a> Solver<'a> {
    pub(super) fn new(mesh: Arc<Mesh>, elements: Arc<SurfaceElements>, opts: &'a PipelineOptions) -> Self {
        Solver {
            mesh,
            elements,
            opts,
            emitters: BTreeSet::new(),
            version: 0,
        }
    }

    /// Solves every state in order (offline), or in real time the newest one waiting
    /// (states that a newer one overtook in the queue are superseded and counted; the
    /// last state is always solved). States are solved on `pool`, the run's last one on
    /// `last_pool` (in real time the pipeline's pool: no frame competes for it any more).
    pub(super) fn run(
        mut self,
        pool: &rayon::ThreadPool,
        last_pool: &rayon::ThreadPool,
        rx: Receiver<HandOff>,
        tx: Sender<(Arc<MaterialSnapshot>, Vec<Instant>)>,
        verdicts: Sender<Verdict>,
        shared: &super::stages::Shared,
    ) -> SolveStats {
        let mut st = SolveStats {
            snapshot: Timings::default(),
            superseded: 0,
        };
        while let Ok(HandOff {
            mut state,
            mut arrivals,
            mut last,
        }) = rx.recv()
        {
            if self.opts.realtime {
                while let Ok(newer) = rx.try_recv() {
                    state = newer.state;
                    arrivals.extend(newer.arrivals);
                    last = newer.last;
                    st.superseded += 1;
                }
            }
            let t = Instant::now();
            let on = if last { last_pool } else { pool };
            // The solve's own CPU time (on a one-thread pool, what it would take alone): what
            // the finish phase keeps back for the final snapshot, which it solves alone.
            let (snap, cpu) = on.install(|| {
                let c0 = thread_cpu_time();
                let snap = self.snapshot(&state);
                (snap, c0.zip(thread_cpu_time()).map(|(a, b)| b.saturating_sub(a)))
            });
            st.snapshot.push(t.elapsed());
            log::debug!(
                "snapshot {} solved in {:.0} ms (solve thread's CPU {:.0} ms) on {} threads, {} cached irradiance samples",
                snap.version,
                t.elapsed().as_secs_f64() * 1e3,
                cpu.unwrap_or_default().as_secs_f64() * 1e3,
                on.current_num_threads(),
                state.irradiance.cached_samples()
            );
            let single = on.current_num_threads() == 1;
            shared.set_solve_time(
                cpu.filter(|_| single).unwrap_or_else(|| t.elapsed()),
                state.irradiance.cached_samples(),
            );
            drop(state);
            let min = self.opts.skip_diffuse_after;
            let diffuse = if min == 0 {
                BTreeSet::new()
            } else {
                snap.objects
                    .iter()
                    .filter(|o| o.diffuse_only && !o.emitter && o.uncertainty.brdf_observations >= min)
                    .map(|o| o.id)
                    .collect()
            };
            let glossy = snap
                .objects
                .iter()
                .filter(|o| !o.diffuse_only && !o.emitter)
                .map(|o| o.id)
                .collect();
            let _ = verdicts.send(Verdict { diffuse, glossy });
            if tx.send((snap, arrivals)).is_err() {
                break;
            }
        }
        st
    }

    /// Computes a snapshot of `st`: the radiosity fixed point of `estimate::unobserved`
    /// (irradiance with the unobserved surfaces' light solved for, and albedo; deterministic
    /// within the snapshot), the BRDF fits, and what is published per object and per vertex
    /// ([`crate::estimate::snapshot`]).
    fn snapshot(&mut self, st: &EstimatorState) -> Arc<MaterialSnapshot> {
        use rayon::prelude::*;
        self.version += 1;
        let up = match self.opts.up {
            Some(axis) => Some(UpDirection::given(axis, &st.camera_up)),
            None => UpDirection::detect(&st.camera_up, &self.mesh),
        };
        let solved = solve_unobserved(
            &st.irradiance,
            &st.field,
            up.as_ref().map(|u| glam::Vec3::from_array(u.direction)),
            &self.opts.albedo,
            &self.opts.unobserved,
        );
        log::debug!(
            "snapshot {}: unexplained light {:.3}, accepted {}, gain {:.3}, F {:.1} ({} cells, {} objects, {} \
             regions), inferred {:?}, {} iterations",
            self.version,
            solved.light.unexplained,
            solved.light.accepted,
            solved.light.gain,
            solved.light.f_statistic,
            solved.light.cells,
            solved.light.objects,
            solved.light.regions,
            solved.light.emitters,
            solved.iterations
        );
        if !solved.clipped_floors.is_empty() {
            let clipped: Vec<(u32, u64, f64)> = st
                .field
                .objects()
                .into_iter()
                .filter(|(_, o)| o.clipped_pixels > 0)
                .map(|(id, o)| (id, o.clipped_pixels, o.clipped_share()))
                .collect();
            log::debug!(
                "snapshot {}: clipped pixels (object, pixels, share) {clipped:?}",
                self.version
            );
            log::debug!(
                "snapshot {}: clipped emitters {:?}, floors {:?}, unconstrained {:?}, share {:.3}",
                self.version,
                solved.clipped.emitters,
                solved.clipped_floors,
                solved.clipped.unconstrained,
                solved.clipped.unexplained
            );
        }
        // Incident radiance for the BRDF fits: the field's mean, unobserved elements as solved.
        let radiance: Vec<Rgb> = solved.radiance.iter().map(|r| r.unwrap_or(Rgb::ZERO)).collect();
        self.emitters = snapshot::emitters(&solved.albedo);
        let emitters = &self.emitters;
        let fits: Vec<_> = st
            .fits
            .par_iter()
            .map(|(id, fit)| {
                if emitters.contains(id) || fit.kept() == 0 {
                    None
                } else {
                    fit.fit(&|e| radiance[e as usize])
                }
            })
            .collect();
        if log::log_enabled!(log::Level::Debug) {
            for ((id, _), f) in st.fits.iter().zip(&fits) {
                let Some(f) = f else { continue };
                log::debug!(
                    "snapshot {} object {id}: roughness {:.3} specular {:.3} (sigmas {:.3}, {:.3}), explained {:.3}, \
                     diffuse {}, {} observations on {} elements",
                    self.version,
                    f.roughness,
                    f.specular,
                    f.roughness_sigma,
                    f.specular_sigma,
                    f.explained,
                    f.diffuse_only,
                    f.observations,
                    f.elements
                );
            }
        }
        let corrected = snapshot::lobe_corrected_albedo(&st.fits, &fits, &radiance, &solved.irradiance);
        let radiance_summary = st.field.objects();
        let objects = snapshot::object_estimates(
            &st.fits,
            &fits,
            &snapshot::SnapshotInputs {
                report: &solved.albedo,
                radiance: &radiance_summary,
                emitters,
                corrected: &corrected,
                observations: &st.observations,
                names: self.opts.names.as_ref(),
                light_shares: &solved.light.object_shares,
                clipped: &solved.clipped,
            },
        );
        let (vertex_albedo, vertex_confidence) = snapshot::vertex_albedo(
            &self.mesh,
            &self.elements,
            &solved.albedo,
            &objects,
            &corrected,
            emitters,
        );
        Arc::new(MaterialSnapshot {
            version: self.version,
            frames_seen: st.frames_seen,
            frames_used: st.frames_used,
            objects,
            vertex_albedo,
            vertex_confidence,
            view: st.last_view,
            up,
            light: snapshot::light_report(
                &solved.light,
                &solved.assumed_ceilings,
                &solved.clipped,
                &radiance_summary,
                self.opts.names.as_ref(),
            ),
            finish: st.finish.clone(),
            mesh: self.mesh.clone(),
        })
    }
}
