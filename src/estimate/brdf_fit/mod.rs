//! The per-object BRDF fit: roughness and specular amount of the simplified Disney model from
//! the view-dependent part of the observed radiance, with the supplement's importance-sampled
//! estimator of the non-diffuse integral (eqs. 2-10).
//!
//! **The model.** An observation of element `e` from direction `wo` reads
//! `L = rho_e / pi * E_e + I_nd(wo; phi, psi)`. For a fixed roughness `phi`,
//! `f_nd = F0 a(wi, wo) + b(wi, wo)` ([`crate::brdf::non_diffuse_parts`]), so
//! `I_nd = F0 A + B` with `A = int a L cos`, `B = int b L cos`, each estimated by eq. 2 with
//! the mixture density of eq. 4 (`N` directions per observation and grid roughness).
//!
//! **Eliminating the albedo.** `rho_e` is unknown per element, but it is the same for every
//! view of that element. Subtracting each element's mean over its observations removes it:
//! `(L - mean L) - (B - mean B) = F0 (A - mean A)`. The specular amount is then a closed-form
//! least-squares solution over all centred observations of the object, per grid roughness,
//! and the roughness is the one of least residual: the grid's best, its bracket bisected
//! three times ([`BrdfFitOptions::refine_steps`]), then a parabola through the best point and
//! its neighbours. The bisections come first because the residual has a kink where the
//! specular amount reaches its bound, and a parabola through coarse grid points across the
//! kink puts the minimum well off. Errors of the irradiance `E` do not enter the fit at all;
//! only the view-dependent variation does, which is what the lobe explains.
//!
//! **The diffuse part within an element.** The views of an element see different points of
//! it, and the diffuse radiance is `rho_e D(x)` at the point seen, `D = (1/pi) int L cos`,
//! not one value per element. Where the light changes steeply within elements (a box beside
//! the one it carries, a table top under a lamp) that variation is view-dependent to the fit
//! and a broad lobe takes it up: on the zoo such Lambertian objects read as glossy, and the
//! lobe's removal cost their albedo 20-30 %. So each observation's `D` is estimated from its
//! own cached directions (weights `cos / p`, the same two halves), `rho_e` is `sum L / sum D`
//! over the element's observations, and `rho_e D` is subtracted with `B` before centring.
//! `D`'s Monte Carlo noise averages out of the split-half products but not out of their
//! scatter: on a wall, whose light varies little within an element, the noise is most of
//! `D`'s variation and would hand the fit random correlations. The subtraction is therefore
//! scaled by its reliability over the object (the split-half products of the centred halves
//! over their mean square, in `[0, 1]`): wholly where the variation is real, not at all
//! where it is noise. The lobe's share of the variance ([`BrdfFit::explained`]) is what it
//! takes off the residual, measured against the centred variance before the diffuse
//! variation is taken out ([`BrdfFitOptions::diffuse_variation`] turns all this off).
//!
//! **One sample set for every roughness.** An observation draws `N` directions from the
//! mixture density `p_k` of eq. 4 for each of the `K` grid roughness values. All `K x N`
//! directions together are a sample of the average density `p = (1/K) sum_k p_k`, so `A` and
//! `B` at *any* roughness are estimated from all of them with the weights `cos / p` (the
//! balance heuristic of multiple importance sampling: unbiased, and never much noisier than
//! the `N` directions drawn for that roughness alone). Evaluating every roughness on the same
//! directions makes the residual a smooth function of the roughness; independent directions
//! per grid value would give each value its own Monte Carlo noise, and the best roughness and
//! its specular amount would jump between neighbouring grid values.
//!
//! **The pixel's footprint.** A pixel's value is the radiance averaged over its footprint
//! (renderers and sensors box-filter). On a finely tessellated glossy object a footprint
//! spans several facets whose mirror directions differ by more than a sharp lobe is wide
//! (a 0.45 m icosphere of 5 120 faces at 2 m in a 128-pixel frame: about 8 degrees between
//! neighbouring facets' reflections, a lobe of roughness 0.15 about 3 degrees wide), so the
//! centre hit's normal alone predicts a highlight the pixel does not show, or misses one it
//! does. With a [`PixelFootprint`], an observation casts one sub-pixel ray into each cell of
//! a jittered 2 x 2 grid over its pixel, and its directions are drawn at those points in turn
//! (each with its own normal and view direction): `A` and `B` then estimate the footprint's
//! average, as the pixel measured it. Four extra rays per observation.
//!
//! **Stratified directions.** Within each half (even and odd samples, kept independent), the
//! lobe choice of each grid roughness's directions is stratified (as many cosine as GGX
//! directions) and the two direction uniforms of each lobe run along one randomly shifted R2
//! low-discrepancy sequence ([`crate::sampling::lowdiscrepancy::r2`]) over the whole half.
//! Each direction still has its grid density's distribution, so the estimate stays unbiased;
//! the footprint points are taken in turn from a random start per grid value and half, so
//! every point draws from each lobe equally often in expectation.
//!
//! **Uncertainty.** The elements are split into 16 groups (by a hash of the element index)
//! and the whole selection (grid minimum, parabola, specular amount interpolated at the
//! refined roughness) is repeated without each group; the delete-a-group jackknife variance
//! of those repeats is the reported sigma. It carries the Monte Carlo noise of the directions
//! and the scatter of the observations, which the residual's curvature does not (it
//! understates the scatter over seeds a hundredfold).
//!
//! **Online and bounded.** Each object keeps a reservoir (Algorithm R, keyed random numbers,
//! so deterministic for a fixed observation order) of at most `reservoir` observations. A kept
//! observation casts its `K x N` rays once and caches the elements they hit, the directions and
//! their weights `cos / p`; the fit re-evaluates `a` and `b` at the roughness it tries and
//! re-gathers the incident radiance from the current radiance field (no new rays), so early
//! observations benefit from light observed later. Memory is bounded whatever the sequence
//! length.
//!
//! **Top-ups.** What limits the fit of a small, sharp-lobed object is the Monte Carlo noise
//! of `A` and `B`, not the number of observations. [`ObjectBrdfFit::top_up`] casts further
//! batches of directions for stored observations (drawn exactly as the first, each batch with
//! its own keyed stream, so the estimate stays unbiased), up to
//! [`BrdfFitOptions::max_samples_per_lobe`]; the pipeline spends on it what the offers leave
//! of an object's per-frame ray share (late in a capture, when the reservoir is full, most
//! offers are not kept and cost nothing) and, at the end of a stream, what the shares could
//! not give, for the objects a snapshot found glossy.
//!
//! **Layout.** This file holds the options, the observation and result types and the fit's
//! top level ([`ObjectBrdfFit::fit`]); beside it:
//! - `reservoir.rs`: offers into the reservoir and top-up batches;
//! - `directions.rs`: footprint points, drawing and casting the cached directions, and
//!   gathering `A` and `B` from them;
//! - `solve.rs`: the split-half least squares per roughness and the search for the best
//!   roughness (grid, bisections, parabola);
//! - `jackknife.rs`: the delete-a-group jackknife sigmas and the roughness confidence set.

use std::collections::HashMap;

use glam::Vec3;

use crate::camera::Camera;
use crate::Rgb;

mod directions;
mod jackknife;
mod reservoir;
mod solve;

use directions::Stored;
use jackknife::{confidence_range, jackknife_sigmas, JACKKNIFE_GROUPS};
use solve::{argmin, refine_minimum, Layout, Solve};

/// Marker of a cached sample whose ray left the scene (no incident radiance).
pub const MISS: u32 = u32::MAX;

/// Largest normal-incidence reflectance of the model (specular amount 1).
pub const F0_MAX: f32 = 0.08;

/// One observation of a surface point of the object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpecularObservation {
    /// The surface element (mesh triangle) observed.
    pub element: u32,
    /// World position of the observed point.
    pub position: Vec3,
    /// Unit shading normal ([`crate::mesh::Mesh::shading_normal`]: the interpolated vertex
    /// normal of a smooth-shaded mesh, else the face normal); where it turns away from `wo`
    /// the fit uses the geometric normal instead, as the path tracer shades.
    pub normal: Vec3,
    /// Unit geometric (face) normal, on the side of `wo`: directions below it leave into the
    /// surface and carry no light, whatever the shading normal says.
    pub geometric_normal: Vec3,
    /// Unit direction from the point towards the camera.
    pub wo: Vec3,
    /// Observed linear radiance.
    pub radiance: Rgb,
    /// The pixel the radiance was measured through, when known: the fit then models the
    /// pixel's footprint (module docs, "The pixel's footprint").
    pub footprint: Option<PixelFootprint>,
}

/// The camera and pixel of an observation: a pixel's value is the radiance averaged over its
/// footprint (a box filter), which on a finely faceted glossy surface spans facets whose
/// mirror directions differ by more than a sharp lobe is wide.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PixelFootprint {
    /// The camera the pixel belongs to.
    pub camera: Camera,
    /// The pixel's centre (column, row; centres at integer coordinates).
    pub pixel: [f32; 2],
}

/// Sub-pixel points per observation over its footprint (a jittered 2 x 2 grid).
pub const FOOTPRINT_POINTS: usize = 4;

/// Settings of the fit.
#[derive(Clone, Debug, PartialEq)]
pub struct BrdfFitOptions {
    /// Perceptual roughness values whose mixture densities the directions are drawn from, and
    /// at which the residual is evaluated before refinement (ascending).
    pub roughness_grid: Vec<f32>,
    /// Directions per observation drawn from each grid roughness's density (rounded up to an
    /// even number: the two halves of the split-half products). Every roughness is evaluated
    /// with all `K x N` of them. Default 8: these are the directions an offer casts, and
    /// top-ups add more later ([`Self::max_samples_per_lobe`]); `docs/benchmarks.md` ("bench
    /// sweep") has what more directions per offer buy.
    pub samples_per_lobe: u32,
    /// Directions per lobe a stored observation may reach by top-ups ([`ObjectBrdfFit::top_up`]):
    /// further batches of `samples_per_lobe` directions each, drawn like the first. 0 or a
    /// value at most `samples_per_lobe`: no top-ups. Default 32, which roughly halves the
    /// glossy objects' errors of 8 for about 1.1x the replay time (64 gains little more for
    /// 1.3-1.6x). Memory: up to `reservoir x grid x max_samples_per_lobe` cached samples
    /// (24 bytes each) per glossy object, 27.6 MB at the defaults.
    pub max_samples_per_lobe: u32,
    /// Observations kept per object (reservoir size).
    pub reservoir: usize,
    /// Observations seen more grazing than this (`n . wo`, shading normal) are not offered
    /// to the fit. Real diffuse reflection departs from Lambert's most at grazing views (it
    /// darkens or brightens there: rough-surface retro-reflection, the Fresnel weighting of
    /// the diffuse lobe in Disney's and other models), a view dependence the model's lobe
    /// cannot take and that hides a weak lobe's signal: on the zoo's principled sphere
    /// (roughness 0.2, specular 0.5) the fit with every view explains none of the variance.
    /// Default [`MIN_COS_DIFFUSE`](crate::estimate::radiance::MIN_COS_DIFFUSE), the radiance
    /// field's.
    pub min_cos_view: f32,
    /// Whether the fit takes out the diffuse radiance's variation within each element
    /// (module docs, "The diffuse part within an element"), not only its element mean. Default true.
    pub diffuse_variation: bool,
    /// Below this specular amount an object is reported as diffuse.
    pub diffuse_specular: f32,
    /// Below this fraction of view-dependent variance explained by the lobe, an object is
    /// reported as diffuse (its view dependence is noise, not a lobe), unless the lobe is
    /// significant ([`Self::significant_explained`]).
    pub diffuse_explained: f32,
    /// A lobe that explains less than [`Self::diffuse_explained`] but at least this fraction
    /// is kept when its specular amount is at least [`Self::significant_sigmas`] jackknife
    /// sigmas: a broad lobe seen through noisy frames explains little of the centred
    /// variance (most of it is the frames' noise) and is still well determined. A specular
    /// amount at its bound in every jackknife repeat (sigma 0) is not evidence of this kind:
    /// a diffuse object whose irradiance changes steeply within its elements (a table under
    /// a lamp) drives the fit to the bound. Default 0.15: above what diffuse objects of the
    /// synthetic scenes explain (at most 0.11), below what the studio's satin ball does
    /// (0.20-0.42).
    pub significant_explained: f32,
    /// Sigmas of the specular amount that make a weakly explaining lobe significant.
    pub significant_sigmas: f32,
    /// A lobe whose specular amount sits at its bound in every jackknife repeat is reported
    /// diffuse when it explains less than this fraction of the view-dependent variance
    /// ([`Self::reports_diffuse`]). Default 0.5: the zoo's false lobes of that kind explain
    /// 0.32-0.42, its real lobes at the bound 0.66-1.0.
    pub pinned_explained: f32,
    /// Standard errors of a cost difference within which a grid roughness belongs to the
    /// fit's confidence set ([`BrdfFit::roughness_range`]).
    pub curve_sigmas: f32,
    /// Bisections of the bracket around the grid minimum before the parabola (two solves
    /// each). Default 3: the bracket shrinks 8-fold.
    pub refine_steps: u32,
}

impl BrdfFitOptions {
    /// Whether a fit of specular amount `psi` (jackknife sigma `psi_sigma`) explaining the
    /// fraction `explained` of the view-dependent variance is reported diffuse:
    /// - a specular amount below [`Self::diffuse_specular`];
    /// - a specular amount at its upper bound in every jackknife repeat (sigma 0): the data
    ///   asks, in every subset of the elements, for a lobe stronger than any the model has.
    ///   A real lobe at the model's limit (a strong sharp lobe whose dielectric Fresnel is
    ///   not Schlick's) still explains most of the view dependence (0.66-1.0 on the zoo);
    ///   below [`Self::pinned_explained`] it is something the model lacks (diffuse tables
    ///   beside lamps under steep irradiance gradients explain 0.32-0.42);
    /// - a lobe explaining less than [`Self::diffuse_explained`], unless it is significant
    ///   ([`Self::significant_explained`], [`Self::significant_sigmas`]; a sigma of 0 is no
    ///   significance).
    pub fn reports_diffuse(&self, psi: f32, psi_sigma: f32, explained: f32) -> bool {
        let pinned = psi >= 1.0 && psi_sigma == 0.0;
        let significant =
            explained >= self.significant_explained && psi_sigma > 0.0 && psi >= self.significant_sigmas * psi_sigma;
        psi < self.diffuse_specular
            || (pinned && explained < self.pinned_explained)
            || (explained < self.diffuse_explained && !significant)
    }
}

impl Default for BrdfFitOptions {
    fn default() -> Self {
        BrdfFitOptions {
            roughness_grid: vec![0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.85, 1.0],
            samples_per_lobe: 8,
            max_samples_per_lobe: 32,
            reservoir: 3000,
            min_cos_view: crate::estimate::radiance::MIN_COS_DIFFUSE,
            diffuse_variation: true,
            diffuse_specular: 0.05,
            diffuse_explained: 0.3,
            significant_explained: 0.15,
            significant_sigmas: 3.0,
            pinned_explained: 0.5,
            curve_sigmas: 1.0,
            refine_steps: 3,
        }
    }
}

/// The result of a fit.
#[derive(Clone, Debug, PartialEq)]
pub struct BrdfFit {
    /// Perceptual roughness.
    pub roughness: f32,
    /// Specular amount (F0 = 0.08 x specular).
    pub specular: f32,
    /// One-sigma uncertainty of the roughness: delete-a-group jackknife over 16 groups of
    /// elements (the whole selection, grid minimum and parabola, repeated without each
    /// group), so it carries the Monte Carlo noise of the directions and the scatter of the
    /// observations alike.
    pub roughness_sigma: f32,
    /// One-sigma uncertainty of the specular amount (the same jackknife).
    pub specular_sigma: f32,
    /// The confidence set of the roughness: the range of grid values (and the fitted value)
    /// whose residual exceeds the least by less than [`BrdfFitOptions::curve_sigmas`]
    /// jackknife standard errors of the difference.
    pub roughness_range: [f32; 2],
    /// True when the view-dependent signal does not call for a specular lobe.
    pub diffuse_only: bool,
    /// Fraction of the centred (view-dependent) variance that the fitted lobe explains (module
    /// docs, "The diffuse part within an element").
    pub explained: f32,
    /// Per evaluated roughness (the grid and the refinement's points, ascending):
    /// (roughness, best specular amount, residual sum of squares).
    pub curve: Vec<(f32, f32, f64)>,
    /// Observations in the reservoir.
    pub observations: usize,
    /// Elements seen in at least two reservoir observations (those that carry the fit).
    pub elements: usize,
}

/// The online fit of one object.
#[derive(Clone, Debug)]
pub struct ObjectBrdfFit {
    object: u32,
    opts: BrdfFitOptions,
    /// Seed of the fit's keyed random streams (offers' reservoir choice, directions).
    seed: u64,
    offered: u64,
    stored: Vec<Stored>,
    /// The stored observation the next top-up goes to (round robin).
    cursor: usize,
}

impl ObjectBrdfFit {
    /// An empty fit for object `object`, its random streams keyed by `seed`.
    pub fn new(object: u32, opts: BrdfFitOptions, seed: u64) -> Self {
        ObjectBrdfFit {
            object,
            opts,
            seed,
            offered: 0,
            stored: Vec::new(),
            cursor: 0,
        }
    }

    /// Observations offered so far.
    pub fn offered(&self) -> u64 {
        self.offered
    }

    /// Rays a kept observation casts at most (grid roughness values x samples per lobe, plus
    /// the [`FOOTPRINT_POINTS`] sub-pixel rays of an observation with a footprint).
    pub fn rays_per_observation(&self) -> u64 {
        self.opts.roughness_grid.len() as u64 * self.samples_per_lobe() as u64 + FOOTPRINT_POINTS as u64
    }

    /// Observations kept in the reservoir.
    pub fn kept(&self) -> usize {
        self.stored.len()
    }

    /// Rays one top-up batch casts (grid roughness values x samples per lobe).
    pub fn rays_per_top_up(&self) -> u64 {
        self.opts.roughness_grid.len() as u64 * self.samples_per_lobe() as u64
    }

    fn max_batches(&self) -> u32 {
        (self.opts.max_samples_per_lobe as usize / self.samples_per_lobe()).max(1) as u32
    }

    fn samples_per_lobe(&self) -> usize {
        (self.opts.samples_per_lobe.max(1) as usize).div_ceil(2) * 2
    }

    /// The mean non-diffuse radiance `F0 A + B` of each element in the reservoir at the
    /// fitted parameters: what to subtract from the element's mean
    /// observed radiance to get its diffuse part. Pairs (element, mean I_nd).
    pub fn mean_non_diffuse(&self, fit: &BrdfFit, radiance_of: &dyn Fn(u32) -> Rgb) -> Vec<(u32, Rgb)> {
        if self.stored.is_empty() || fit.diffuse_only {
            return Vec::new();
        }
        let f0 = fit.specular * F0_MAX;
        let ab = self.gather(fit.roughness, radiance_of);
        let mut acc: HashMap<u32, (Rgb, u32)> = HashMap::new();
        for (s, [(a1, b1), (a2, b2)]) in self.stored.iter().zip(ab) {
            let e = acc.entry(s.element).or_insert((Rgb::ZERO, 0));
            e.0 += (a1 + a2) * (0.5 * f0) + (b1 + b2) * 0.5;
            e.1 += 1;
        }
        let mut out: Vec<(u32, Rgb)> = acc.into_iter().map(|(e, (s, c))| (e, s / c as f32)).collect();
        out.sort_by_key(|p| p.0);
        out
    }

    /// The object's diffuse albedo with the fitted lobe taken out of every observation:
    /// `pi * sum (L - F0 A - B) / sum E` over the reservoir's observations (all `N` samples),
    /// with `E` the irradiance of each observation's element (`irradiance_of`, `None` skips
    /// the observation). Clamped to [0, 1]; `None` without usable observations. This is the
    /// albedo to report for a glossy object: the robust diffuse radiance of the albedo module
    /// still holds the part of the lobe that every view sees.
    pub fn diffuse_albedo(
        &self,
        fit: &BrdfFit,
        radiance_of: &dyn Fn(u32) -> Rgb,
        irradiance_of: &dyn Fn(u32) -> Option<Rgb>,
    ) -> Option<Rgb> {
        if self.stored.is_empty() {
            return None;
        }
        let f0 = if fit.diffuse_only { 0.0 } else { fit.specular * F0_MAX };
        let ab = self.gather(fit.roughness, radiance_of);
        let (mut num, mut den) = (glam::DVec3::ZERO, glam::DVec3::ZERO);
        for (s, [(a1, b1), (a2, b2)]) in self.stored.iter().zip(ab) {
            let Some(e) = irradiance_of(s.element) else { continue };
            let ind = (a1 + a2) * (0.5 * f0) + (b1 + b2) * 0.5;
            num += (s.radiance - ind).as_dvec3();
            den += e.as_dvec3();
        }
        if den.min_element() <= 0.0 {
            return None;
        }
        Some((num * std::f64::consts::PI / den).as_vec3().clamp(Rgb::ZERO, Rgb::ONE))
    }

    /// Fits roughness and specular to the stored observations, with incident radiance
    /// `radiance_of(element)` (the current radiance field; unobserved elements filled by the
    /// caller). `None` when no element has two observations.
    pub fn fit(&self, radiance_of: &dyn Fn(u32) -> Rgb) -> Option<BrdfFit> {
        let layout = self.layout(radiance_of);
        let multi = layout.counts.iter().filter(|&&c| c >= 2).count();
        if multi == 0 {
            return None;
        }
        let grid = &self.opts.roughness_grid;
        let solved: Vec<Solve> = grid.iter().map(|&phi| self.solve(phi, &layout, radiance_of)).collect();
        let points = self.bisect_around_minimum(&solved, &layout, radiance_of);
        let fine: Vec<f32> = points.iter().map(|p| p.0).collect();
        let curve: Vec<(f32, f32, f64)> = points
            .iter()
            .map(|(phi, r)| (*phi, (r.f0 / F0_MAX as f64) as f32, r.cost))
            .collect();
        let fine_costs: Vec<f64> = points.iter().map(|p| p.1.cost).collect();
        let (kfine, phi_refined) = refine_minimum(&fine, &fine_costs)?;
        let (mut phi, mut psi) = (curve[kfine].0, curve[kfine].1);
        let mut best = points[kfine].1;
        // The grid alone for the jackknife and the confidence set: with the refined points
        // every repeat resolves the curve's flat bottom, and the sigmas of noisy fits come
        // out about twice those that cover the errors over seeds.
        let costs: Vec<f64> = solved.iter().map(|r| r.cost).collect();
        let kbest = argmin(costs.len(), |i| costs[i])?;
        if phi_refined != fine[kfine] {
            phi = phi_refined;
            // The same directions serve every roughness: solve again at the refined one.
            best = self.solve(phi, &layout, radiance_of);
            psi = (best.f0 / F0_MAX as f64) as f32;
        }
        // Per grid value and jackknife group: (F0, cost) without that group.
        let without: Vec<[(f64, f64); JACKKNIFE_GROUPS]> =
            solved.iter().map(|r| std::array::from_fn(|g| r.without(g))).collect();
        let (phi_sigma, psi_sigma) = jackknife_sigmas(grid, &without);
        let (lo, hi) = confidence_range(grid, &solved, &without, kbest, phi, self.opts.curve_sigmas);
        // The lobe's share of the view-dependent variance: what it takes off the residual
        // left by the diffuse variation, against the plain centred variance (the diffuse
        // variation is no lobe's doing, and the split-half residual alone can come out near
        // zero or below where noise is all that is left).
        let explained = if best.sll_plain > 0.0 {
            ((best.sll - best.cost) / best.sll_plain).clamp(0.0, 1.0) as f32
        } else {
            0.0
        };
        Some(BrdfFit {
            roughness: phi,
            specular: psi.clamp(0.0, 1.0),
            roughness_sigma: phi_sigma,
            specular_sigma: psi_sigma,
            roughness_range: [lo, hi],
            diffuse_only: self.opts.reports_diffuse(psi, psi_sigma, explained),
            explained,
            curve,
            observations: self.stored.len(),
            elements: multi,
        })
    }

    /// The stored observations grouped by element (module docs, "Eliminating the albedo"):
    /// per distinct element (in order of first appearance) its number of observations, per
    /// observation the index of its element and its predicted diffuse radiance `rho_e D` in
    /// the two halves, centred by element and scaled by its reliability ("The diffuse part
    /// within an element"; zero without [`BrdfFitOptions::diffuse_variation`]).
    fn layout(&self, radiance_of: &dyn Fn(u32) -> Rgb) -> Layout {
        let mut index: HashMap<u32, usize> = HashMap::new();
        let mut counts: Vec<u32> = Vec::new();
        let slot: Vec<usize> = self
            .stored
            .iter()
            .map(|s| {
                let next = index.len();
                let i = *index.entry(s.element).or_insert(next);
                if i == counts.len() {
                    counts.push(0);
                }
                counts[i] += 1;
                i
            })
            .collect();
        if !self.opts.diffuse_variation {
            let diffuse = vec![[Rgb::ZERO; 2]; self.stored.len()];
            return Layout { counts, slot, diffuse };
        }
        let d = self.gather_diffuse(radiance_of);
        // rho_e = sum L / sum D over the element's observations, per channel.
        let mut sums = vec![(glam::DVec3::ZERO, glam::DVec3::ZERO); counts.len()];
        for ((s, [d1, d2]), &i) in self.stored.iter().zip(&d).zip(&slot) {
            sums[i].0 += s.radiance.as_dvec3();
            sums[i].1 += (0.5 * (*d1 + *d2)).as_dvec3();
        }
        let rho: Vec<Rgb> = sums
            .iter()
            .map(|(l, dsum)| {
                let r = glam::DVec3::select(dsum.cmpgt(glam::DVec3::ZERO), *l / *dsum, glam::DVec3::ZERO);
                r.as_vec3().clamp(Rgb::ZERO, Rgb::ONE)
            })
            .collect();
        let mut diffuse: Vec<[Rgb; 2]> = d
            .iter()
            .zip(&slot)
            .map(|([d1, d2], &i)| [rho[i] * *d1, rho[i] * *d2])
            .collect();
        centre_by_element(&mut diffuse, &counts, &slot);
        let r = reliability(&diffuse, &counts, &slot) as f32;
        log::trace!("object {}: diffuse variation reliability {r:.3}", self.object);
        for q in &mut diffuse {
            q[0] *= r;
            q[1] *= r;
        }
        Layout { counts, slot, diffuse }
    }
}

/// Subtracts from each observation's halves their element's means.
fn centre_by_element(q: &mut [[Rgb; 2]], counts: &[u32], slot: &[usize]) {
    let mut mean = vec![[glam::DVec3::ZERO; 2]; counts.len()];
    for (h, &i) in q.iter().zip(slot) {
        mean[i][0] += h[0].as_dvec3() / counts[i] as f64;
        mean[i][1] += h[1].as_dvec3() / counts[i] as f64;
    }
    for (h, &i) in q.iter_mut().zip(slot) {
        h[0] = (h[0].as_dvec3() - mean[i][0]).as_vec3();
        h[1] = (h[1].as_dvec3() - mean[i][1]).as_vec3();
    }
}

/// The share of the element-centred predicted diffuse radiance's variation that is not the
/// Monte Carlo noise of its two halves: `S_12 / ((S_11 + S_22) / 2)`, the split-half products
/// over the elements with at least two observations, in `[0, 1]` (module docs, "The diffuse
/// part within an element").
fn reliability(q: &[[Rgb; 2]], counts: &[u32], slot: &[usize]) -> f64 {
    let (mut s12, mut s11, mut s22) = (0.0, 0.0, 0.0);
    for (h, &i) in q.iter().zip(slot) {
        if counts[i] < 2 {
            continue;
        }
        let (q1, q2) = (h[0].as_dvec3(), h[1].as_dvec3());
        s12 += q1.dot(q2);
        s11 += q1.dot(q1);
        s22 += q2.dot(q2);
    }
    let total = 0.5 * (s11 + s22);
    if total > 0.0 {
        (s12 / total).clamp(0.0, 1.0)
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Pcg32;

    /// Halves of a predicted diffuse radiance over `elements` elements of `per` observations:
    /// a variation within each element of amplitude `signal` shared by both halves, plus
    /// independent noise of standard deviation `noise` in each.
    fn halves(elements: usize, per: usize, signal: f32, noise: f32) -> (Vec<[Rgb; 2]>, Vec<u32>, Vec<usize>) {
        let mut rng = Pcg32::keyed(7, &[elements as u64, per as u64]);
        let mut normal = || {
            let (u1, u2) = (rng.next_f32().max(1e-7), rng.next_f32());
            (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
        };
        let mut q = Vec::new();
        let mut slot = Vec::new();
        for e in 0..elements {
            for k in 0..per {
                let base = 1.0 + e as f32 + signal * (k as f32 / per as f32 - 0.5);
                q.push([Rgb::splat(base + noise * normal()), Rgb::splat(base + noise * normal())]);
                slot.push(e);
            }
        }
        let counts = vec![per as u32; elements];
        centre_by_element(&mut q, &counts, &slot);
        (q, counts, slot)
    }

    #[test]
    fn reliability_of_the_diffuse_variation_separates_signal_from_noise() {
        let (q, counts, slot) = halves(50, 8, 1.0, 0.0);
        assert!(
            (reliability(&q, &counts, &slot) - 1.0).abs() < 1e-9,
            "noise-free halves"
        );
        let (q, counts, slot) = halves(200, 8, 0.0, 0.3);
        let r = reliability(&q, &counts, &slot);
        assert!(r < 0.05, "noise alone: reliability {r}");
        // Signal variance 63/768 (eight evenly spaced values a unit apart in all), noise
        // variance 1: about 0.076.
        let (q, counts, slot) = halves(400, 8, 1.0, 1.0);
        let r = reliability(&q, &counts, &slot);
        assert!((0.04..0.12).contains(&r), "equal parts: reliability {r}");
        // The element means (1 + e) do not count as variation.
        let (q, counts, slot) = halves(50, 8, 0.0, 0.0);
        assert_eq!(reliability(&q, &counts, &slot), 0.0);
    }
}
