//! The reservoir of an object's kept observations (Algorithm R over the offers, keyed random
//! numbers) and the top-up batches that add directions to them.

use glam::Vec3;

use super::directions::Stored;
#[cfg(doc)]
use super::{BrdfFitOptions, FOOTPRINT_POINTS};
use super::{ObjectBrdfFit, SpecularObservation};
use crate::raycast::{Hit, RayCaster};
use crate::rng::Pcg32;

impl ObjectBrdfFit {
    /// Offers an observation; a kept one casts its rays now (`K x N`, plus
    /// [`FOOTPRINT_POINTS`] sub-pixel rays with a footprint) and caches the element each ray
    /// hits (`element_of` maps a hit to its surface element: a triangle, or a cell of one;
    /// `normal_of` to the unit front shading and geometric normals there,
    /// `(shading, geometric)`). Returns the number of rays cast.
    /// Deterministic for a fixed order of offers.
    pub fn offer(
        &mut self,
        obs: &SpecularObservation,
        caster: &RayCaster,
        element_of: &dyn Fn(&Hit) -> u32,
        normal_of: &dyn Fn(&Hit) -> (Vec3, Vec3),
    ) -> u64 {
        let i = self.offered;
        self.offered += 1;
        if !obs.radiance.is_finite()
            || !obs.normal.is_finite()
            || !obs.geometric_normal.is_finite()
            || obs.geometric_normal.dot(obs.wo) <= 0.0
            || obs.normal.dot(obs.wo) < self.opts.min_cos_view
        {
            return 0;
        }
        let mut rng = Pcg32::keyed(self.seed, &[0xB7DF, self.object as u64, i]);
        let slot = if self.stored.len() < self.opts.reservoir {
            None
        } else {
            let j = (rng.next_f64() * (i + 1) as f64) as u64;
            if j >= self.opts.reservoir as u64 {
                return 0;
            }
            Some(j as usize)
        };
        let (points, point_rays) = self.footprint_points(obs, caster, normal_of, &mut rng);
        let samples = self.cast(&points, caster, element_of, &mut rng);
        let rays = samples.len() as u64 + point_rays;
        let s = Stored {
            offer: i,
            batches: 1,
            element: obs.element,
            radiance: obs.radiance,
            points,
            samples,
        };
        match slot {
            None => self.stored.push(s),
            Some(j) => self.stored[j] = s,
        }
        rays
    }

    /// Whether some stored observation can take a top-up batch.
    pub fn wants_top_up(&self) -> bool {
        let max = self.max_batches();
        self.stored.iter().any(|s| s.batches < max)
    }

    /// The share of the top-up batches the stored observations could take that they have
    /// (1 when none is stored): how far [`Self::top_up`] is from done.
    pub fn top_up_progress(&self) -> f32 {
        let max = self.max_batches() as u64;
        let total = self.stored.len() as u64 * max;
        if total == 0 {
            return 1.0;
        }
        let done: u64 = self.stored.iter().map(|s| (s.batches as u64).min(max)).sum();
        done as f32 / total as f32
    }

    /// Casts further batches of directions for stored observations, one batch per
    /// observation in turn (round robin, so every observation gains a batch before any gains
    /// two), within `budget` rays, until each has
    /// [`BrdfFitOptions::max_samples_per_lobe`] directions per lobe. A batch is drawn exactly
    /// like the offer's own directions (same densities, footprint points, stratification, its
    /// own keyed stream), so the estimates `A`, `B` stay unbiased and their Monte Carlo
    /// noise falls with every batch: the fit's accuracy on small sharp-lobed objects is
    /// limited by that noise, not by the number of observations (module docs). Deterministic
    /// for a fixed sequence of offers and top-ups. Returns the rays cast.
    pub fn top_up(&mut self, budget: u64, caster: &RayCaster, element_of: &dyn Fn(&Hit) -> u32) -> u64 {
        let per_batch = self.rays_per_top_up();
        let max = self.max_batches();
        let n = self.stored.len();
        let mut rays = 0;
        let mut idle = 0;
        while idle < n && rays + per_batch <= budget {
            let j = self.cursor % n;
            self.cursor = (j + 1) % n;
            let s = &self.stored[j];
            if s.batches >= max {
                idle += 1;
                continue;
            }
            idle = 0;
            let mut rng = Pcg32::keyed(self.seed, &[0xB7E0, self.object as u64, s.offer, s.batches as u64]);
            let more = self.cast(&s.points, caster, element_of, &mut rng);
            rays += more.len() as u64;
            let s = &mut self.stored[j];
            s.samples = s.samples.iter().chain(more.iter()).copied().collect();
            s.batches += 1;
        }
        rays
    }
}
