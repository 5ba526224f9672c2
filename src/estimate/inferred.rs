//! Light no frame saw: emission inferred on unobserved surfaces from what the observed
//! surfaces need, and the share of their light that the known light does not account for.
//!
//! A capture walked at eye height misses the ceiling and the lamps on it; their light is
//! absent from every irradiance, and every albedo `pi L / E` reads high. The observed
//! radiance over-determines the light, though: an object has one albedo over elements that
//! receive different shares of the missing light (a wall's top sees more of the ceiling
//! than its foot), so what makes an object's elements agree is the missing light.
//!
//! **Model.** For an observed element `i` of a diffuse object `o` (not an emitter), with
//! `a_i = pi L_i` (its robust diffuse radiance), `b_i` the irradiance the known light gives
//! it (observed surfaces, emitters' fills, reflectors' fills) and `G_ik = pi n_ik / n_i` the
//! irradiance per unit radiance from the unobserved part of region `k` (`n_ik` of its
//! `n_i` cosine samples reached it; a region is an object whose unobserved part is filled
//! as a reflector):
//!
//! `a_i t_o = b_i + sum_k G_ik L_k`, `t_o = 1 / rho_o`, `L_k >= 0`.
//!
//! It is linear in `(t_o, L_k)`. Each residual is relative (divided by the element's
//! current irradiance) and weighted by the albedo weights (area x confidence x taper,
//! [`super::albedo`]), normalised to the same total per object, so that a floor of a
//! thousand elements does not outvote a wall of fifty (clipped emitters' rows weigh by
//! area alone: [`solve_clipped_emission`]). The `t_o` are eliminated in closed
//! form (per object the residual is projected orthogonally to its `a`), leaving a small
//! non-negative least-squares problem in the `L_k` (one per region and channel), solved by
//! projected coordinate descent on its normal equations.
//!
//! **Regions.** By default only objects that no frame saw may emit (a lamp on the ceiling
//! that the walk never looked at, the ceiling itself): an object's seen part tells whether
//! it emits, and letting the unseen parts of walls emit fits noise as light (on the zoo's
//! z00, a fifth of the unseen walls' area lit at a third of their reflected radiance).
//! [`InferOptions::partly_observed_regions`] lifts this.
//!
//! **Cells.** A geometry factor from one element's cosine samples is noisy: a floor
//! element of 128 samples reaches a 0.6 m^2 panel with 0, 1 or 2 of them, and regressing
//! on so noisy a factor shrinks the light towards zero (on z00, 7 % of the irradiance
//! inferred for about 25 % missing). The model is linear, so the weighted sum of its
//! equations over the elements of an object within a cell of [`InferOptions::cell_size`]
//! is an equation of the same form, with the samples of all its elements behind its
//! geometry factor; the fit runs on those cells.
//!
//! **Noise.** Even over cells, the geometry factors are noisy, and least squares on a
//! noisy regressor shrinks its coefficient (errors in variables): `M^T M` exceeds the
//! noise-free one by the factors' variance. On the zoo's z01, whose panel is ten times the
//! window, the fit returned 73 % of the true panel from the true state. Each cell's
//! elements are therefore split in two halves (alternately), whose factors are independent
//! estimates of the same geometry; the products of one half's factors with the other's
//! estimate the noise-free `M^T M` without that bias. Where the geometry hardly varies
//! over the fit (every point of a closed sphere sees its every part alike), `M^T M` is
//! mostly noise and the light unidentified: the estimate's reliability, the least share of
//! `M^T M` it holds (its least generalised eigenvalue), blends it towards `M^T M`, wholly
//! at a quarter and below, not at all from a half. A cell with one element keeps its own
//! product.
//!
//! **Robust fit.** The model holds for diffuse objects; a glossy object that no fit has
//! found (its highlights in its robust diffuse radiance), a textured one, or one whose
//! light the fills get wrong disagrees with it in a pattern no region explains, and pulls
//! the light to its own error (on z00, the glossy box alone took the panel from 6.7 to
//! 7.2 at the true state). Objects are reweighed by their residual, iteratively (at most
//! [`InferOptions::robust_iterations`]): one whose root-mean-square relative residual
//! `r` exceeds [`InferOptions::robust_scale`] times the objects' median `m` weighs
//! `(scale m / r)^2`. A harder cut (the median itself) fit z00 better still (median error
//! 0.009 against 0.017) but made the light jump with the data: 20 frames at alternating
//! exposures moved the sample room's inferred light by more than twice its sigma. Dividing
//! the rows by the irradiance their radiance predicts instead of the gathered one, whose
//! samples the geometry factors share, did as well on z00 and z01 but moved an albedo of
//! a single frame's room by 10 % between 200 and 1000 repeats of it.
//!
//! **Which regions.** Regions that share a direction (a panel in a ceiling that no frame
//! saw) are nearly collinear, and the fit spreads a panel's light over the ceiling around
//! it. Lit regions are eliminated backwards: the one whose removal raises the residual
//! least goes while its F statistic (the rise per unknown against the residual per
//! degree of freedom) stays below [`InferOptions::min_region_f`], with a hysteresis over
//! the fixed point's iterates (a region the previous iterate lit needs half the statistic
//! to stay; one it left dark beside lit ones, twice).
//!
//! **Clipped emitters beside unseen light.** Where emitters clipped, their emission
//! ([`solve_clipped_emission`]) and the unseen light are solved apart, each with the
//! other's current estimate as known light, and the unbiased fit takes the clipped
//! emitters' light: on the 8-bit z01 it left the clipped window at its clip level, the
//! unseen panel at 1.20-1.28 of its flux and the blue wall beside them an emitter, in both
//! seeds. There the plain fit runs ([`InferOptions::unbiased`] off) until the two are
//! solved together.
//!
//! **Accepted only when the data ask for it.** Texture, glossiness the robust diffuse
//! estimate kept and Monte Carlo noise also make an object's elements disagree, but not in
//! the pattern of a region's geometry factors. The inferred light is accepted when it
//! removes at least [`InferOptions::min_gain`] of the residual sum of squares *and* its
//! F statistic (the reduction per unknown against the remaining residual per degree of
//! freedom) exceeds [`InferOptions::min_f`] (an iterate of the fixed point that follows
//! one which accepted light keeps it down to [`InferOptions::keep_gain`]), both with the
//! robust fit's weights. Uncertainties are the least-squares ones (`s^2 H^-1` over the
//! active unknowns, `H` the matrix solved).
//!
//! **Unexplained light.** [`LightBalance::unexplained`] is the share of the fitted
//! elements' irradiance that the fit attributes to light from unobserved surfaces beyond
//! their reflector fills (luminance, weighted as the fit): 0 when the known light accounts
//! for what the surfaces send; reported whether or not the inference was accepted, so that
//! a snapshot says when its light does not add up.

use std::collections::BTreeMap;

use glam::DVec3;

use super::albedo::{confidence_taper, AlbedoOptions, AlbedoReport};
use super::irradiance::{ElementIrradiance, IrradianceOperator};
use super::radiance::RadianceField;
use crate::color::luminance;
use crate::Rgb;

/// Settings of [`infer_light`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InferOptions {
    /// Infer light at all (false: the fit still runs and reports [`LightBalance`], nothing
    /// is accepted). Default true.
    pub enabled: bool,
    /// Elements an object needs in the fit to take part. Default 8.
    pub min_elements: usize,
    /// Share of the residual sum of squares the inferred light must remove. Default 0.25.
    pub min_gain: f64,
    /// The same for light the previous iterate of the fixed point accepted (a hysteresis,
    /// so that light whose gain sits near `min_gain` is not accepted and rejected in turn).
    /// Default 0.125.
    pub keep_gain: f64,
    /// F statistic the inferred light must exceed. Default 30.
    pub min_f: f64,
    /// A region takes part when the fitted elements' samples reach it with at least this
    /// mean share (each object weighing the same). Default 0.002.
    pub min_region_share: f64,
    /// Edge of the cubic cells the fit sums its elements over, per object (module docs,
    /// "Cells"), m; 0 fits every element on its own. Default 0.5.
    pub cell_size: f32,
    /// Let the unobserved parts of partly observed objects emit too, not only objects no
    /// frame saw (module docs, "Regions"). Default false.
    pub partly_observed_regions: bool,
    /// Reweighing passes of the robust fit (module docs, "Robust fit"); 0 weighs every
    /// object alike. Default 5.
    pub robust_iterations: usize,
    /// An object whose residual (root mean square, relative) exceeds this multiple of the
    /// objects' median weighs `(multiple x median / residual)^2`. Default 1.5.
    pub robust_scale: f64,
    /// F statistic a lit region must keep to stay in the fit (module docs, "Which
    /// regions"). Default 10.
    pub min_region_f: f64,
    /// The unbiased, robust fit: the normal matrix from the cells' halves ("Noise"), the
    /// robust weights and the elimination of regions; false solves plain least squares over every region, each
    /// object alike. Default true; [`super::unobserved`] turns it off where clipped
    /// emitters are solved (module docs, "Clipped emitters beside unseen light").
    pub unbiased: bool,
}

impl Default for InferOptions {
    fn default() -> Self {
        InferOptions {
            enabled: true,
            min_elements: 8,
            min_gain: 0.25,
            keep_gain: 0.125,
            min_f: 30.0,
            min_region_share: 0.002,
            cell_size: 0.5,
            partly_observed_regions: false,
            robust_iterations: 5,
            robust_scale: 1.5,
            min_region_f: 10.0,
            unbiased: true,
        }
    }
}

/// Emission inferred on the unobserved part of one object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InferredEmitter {
    /// Object id.
    pub object: u32,
    /// Inferred radiance of its unobserved elements, per channel (linear).
    pub emission: Rgb,
    /// One-sigma uncertainty of `emission` (least squares; module docs).
    pub sigma: Rgb,
    /// Area of its unobserved elements, m^2.
    pub area: f64,
}

impl InferredEmitter {
    /// Radiant flux of a Lambertian emitter of this radiance and area, `pi L A`, per channel.
    pub fn power(&self) -> DVec3 {
        self.emission.as_dvec3() * (std::f64::consts::PI * self.area)
    }
}

/// The result of [`infer_light`]: whether the known light accounts for the observed
/// radiance, and the light inferred where it does not.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LightBalance {
    /// Share of the fitted elements' irradiance attributed to light from unobserved
    /// surfaces beyond their fills (module docs, "Unexplained light"), in `[0, 1]`.
    pub unexplained: f32,
    /// True when the inferred light passed the tests and is part of the solution.
    pub accepted: bool,
    /// The inferred emitters (those with emission above zero in some channel); empty
    /// unless `accepted`.
    pub emitters: Vec<InferredEmitter>,
    /// Share of the residual sum of squares the inferred light removes.
    pub gain: f32,
    /// The F statistic of the inferred light (module docs).
    pub f_statistic: f32,
    /// Rows of the fit: cells of elements ([`InferOptions::cell_size`]).
    pub cells: usize,
    /// Objects in the fit.
    pub objects: usize,
    /// Regions (unobserved parts of objects) the fit could light.
    pub regions: usize,
    /// Per fitted object, its share of [`Self::unexplained`]: the share of its irradiance
    /// attributed to the inferred light (what its albedo rests on if the inference is
    /// wrong, or misses where it was not accepted).
    pub object_shares: BTreeMap<u32, f32>,
    /// [`solve_clipped_emission`] only: the clipped emitters the fit could not constrain
    /// (no fitted object reaches them, or some channel stayed at its floor), left at their
    /// floor.
    pub unconstrained: Vec<u32>,
}

/// One element of the fit.
#[derive(Clone)]
struct Row {
    object: u32,
    centre: glam::Vec3,
    weight: f64,
    radiance: DVec3,
    irradiance: DVec3,
    /// `(region column, G)` pairs.
    geometry: Vec<(usize, f64)>,
    /// A cell's `geometry` from each half of its elements (alternately), where both halves
    /// hold some: two independent estimates of the same factors (module docs, "Noise").
    halves: Option<[Vec<(usize, f64)>; 2]>,
    /// `(region column, variance of G)` where the variance is known (clipped emitters'
    /// unit gathers): the errors-in-variables correction of the normal equations.
    noise: Vec<(usize, f64)>,
}

/// Solves for the light of unobserved surfaces that the observed diffuse surfaces need
/// (module docs). `regions` maps each object whose unobserved part may emit (filled as a
/// reflector) to the emission currently inferred for it (zero at first); `irradiance` is
/// the gather that includes that emission.
pub fn infer_light(
    op: &IrradianceOperator,
    field: &RadianceField,
    irradiance: &[Option<ElementIrradiance>],
    report: &AlbedoReport,
    regions: &BTreeMap<u32, Rgb>,
    albedo_opts: &AlbedoOptions,
    opts: &InferOptions,
) -> LightBalance {
    fit_light(op, field, irradiance, report, regions, None, albedo_opts, opts)
}

/// The emission of the emitters whose pixels clipped ([`RadianceField::clipped_objects`]),
/// from the light they cast: the model of [`infer_light`] with each clipped object as a
/// region over all its elements (observed or not), its radiance `L_k = f_k + x_k` with
/// `f_k` the clip level (`floors`) and `x_k >= 0`, its rows weighted by area alone (not
/// normalised per object: a small object's few cells would carry a whole object's weight,
/// and with its albedo eliminated one noisy cell sets the lamp; on the zoo's z35 a handle of
/// two cells took a lamp from 424 to 345 of its 423). `current` is the emission the
/// `irradiance` was gathered with. Always applied (the light is known to be there; the
/// solve only says how bright): [`LightBalance::emitters`] holds every clipped object with
/// its emission (its floor where the fit cannot reach it, sigma 0 and
/// [`LightBalance::unconstrained`]), [`LightBalance::object_shares`] the share of each
/// fitted object's irradiance that comes from the clipped emitters, and
/// [`LightBalance::unexplained`] its mean.
#[allow(clippy::too_many_arguments)]
pub fn solve_clipped_emission(
    op: &IrradianceOperator,
    field: &RadianceField,
    irradiance: &[Option<ElementIrradiance>],
    report: &AlbedoReport,
    current: &BTreeMap<u32, Rgb>,
    floors: &BTreeMap<u32, Rgb>,
    unit: &BTreeMap<u32, Vec<(f64, f64)>>,
    albedo_opts: &AlbedoOptions,
    opts: &InferOptions,
) -> LightBalance {
    fit_light(
        op,
        field,
        irradiance,
        report,
        current,
        Some((floors, unit)),
        albedo_opts,
        opts,
    )
}

/// A clipped emitter's geometry factor per element: mean and variance of its unit gather.
type UnitGathers = BTreeMap<u32, Vec<(f64, f64)>>;

/// [`infer_light`] (`clipped` `None`) and [`solve_clipped_emission`] (`Some((floors,
/// unit irradiance per object))`).
#[allow(clippy::too_many_arguments)]
fn fit_light(
    op: &IrradianceOperator,
    field: &RadianceField,
    irradiance: &[Option<ElementIrradiance>],
    report: &AlbedoReport,
    regions: &BTreeMap<u32, Rgb>,
    clipped: Option<(&BTreeMap<u32, Rgb>, &UnitGathers)>,
    albedo_opts: &AlbedoOptions,
    opts: &InferOptions,
) -> LightBalance {
    let el = field.elements();
    let pi = std::f64::consts::PI;
    let floors = clipped.map(|c| c.0);
    let unit = clipped.map(|c| c.1);
    let clipped = floors.is_some();
    let columns: Vec<u32> = regions.keys().copied().collect();
    let floor_of = |id: u32| floors.and_then(|f| f.get(&id)).copied().unwrap_or(Rgb::ZERO);
    let column_of: BTreeMap<u32, usize> = columns.iter().enumerate().map(|(i, id)| (*id, i)).collect();
    let group = |t: u32| -> Option<u32> {
        if (t as usize) < el.len() && (clipped || !field.is_observed(t)) {
            column_of.get(&el.object(t)).map(|&c| c as u32)
        } else {
            None
        }
    };
    // The fitted elements, grouped by object.
    let mut by_object: BTreeMap<u32, Vec<Row>> = BTreeMap::new();
    for e in 0..el.len() as u32 {
        let o = el.object(e);
        let Some(a) = report.objects.get(&o) else { continue };
        if a.albedo.is_none() || a.emitter || a.emitter_candidate {
            continue;
        }
        let (Some(d), Some(Some(g))) = (field.diffuse(e), irradiance.get(e as usize)) else {
            continue;
        };
        let taper = confidence_taper(g.observed_fraction, albedo_opts);
        // An element some of whose pixels clipped has lost its brightest views.
        if field.censored(e) {
            continue;
        }
        if taper <= 0.0 || !d.radiance.is_finite() || !g.irradiance.is_finite() || g.irradiance.min_element() <= 0.0 {
            continue;
        }
        // The geometry factors: a clipped emitter's from its unit gather (next-event samples
        // included), unseen regions' from the cosine hits.
        let mut noise = Vec::new();
        let geometry: Vec<(usize, f64)> = match unit {
            Some(unit) => columns
                .iter()
                .enumerate()
                .filter_map(|(k, id)| {
                    let (g, var) = unit
                        .get(id)
                        .and_then(|u| u.get(e as usize))
                        .copied()
                        .unwrap_or((0.0, 0.0));
                    if var > 0.0 {
                        noise.push((k, var));
                    }
                    (g > 0.0).then_some((k, g))
                })
                .collect(),
            None => {
                let (n, counts) = op.hit_counts(e, &group);
                if n == 0 {
                    continue;
                }
                counts
                    .into_iter()
                    .map(|(k, c)| (k as usize, pi * c as f64 / n as f64))
                    .collect()
            }
        };
        let c = el.corners(e);
        let centre = (c[0] + c[1] + c[2]) / 3.0;
        by_object.entry(o).or_default().push(Row {
            object: o,
            centre,
            weight: el.area(e) as f64 * g.observed_fraction as f64 * taper,
            radiance: d.radiance.as_dvec3(),
            irradiance: g.irradiance.as_dvec3(),
            geometry,
            halves: None,
            noise,
        });
    }
    by_object.retain(|_, rows| rows.len() >= opts.min_elements.max(2));
    // Rows summed over cells of `cell_size`: the model is linear, so a weighted sum of its
    // equations is one, with the geometry factors' sampling noise averaged.
    let cell_size = opts.cell_size;
    if cell_size > 0.0 {
        for rows in by_object.values_mut() {
            // Per cell: the summed row, and each half's weight and weighted factors.
            type Half = (f64, Vec<(usize, f64)>);
            let mut cells: BTreeMap<[i32; 3], (Row, [Half; 2], usize)> = BTreeMap::new();
            for r in rows.drain(..) {
                let key = (r.centre / cell_size).floor().as_ivec3().to_array();
                let (c, halves, count) = cells.entry(key).or_insert_with(|| {
                    let row = Row {
                        object: r.object,
                        centre: r.centre,
                        weight: 0.0,
                        radiance: DVec3::ZERO,
                        irradiance: DVec3::ZERO,
                        geometry: Vec::new(),
                        halves: None,
                        noise: Vec::new(),
                    };
                    (row, [(0.0, Vec::new()), (0.0, Vec::new())], 0)
                });
                let half = &mut halves[*count % 2];
                *count += 1;
                half.0 += r.weight;
                for &(k, g) in &r.geometry {
                    match half.1.iter_mut().find(|x| x.0 == k) {
                        Some(x) => x.1 += g * r.weight,
                        None => half.1.push((k, g * r.weight)),
                    }
                }
                c.weight += r.weight;
                c.radiance += r.radiance * r.weight;
                c.irradiance += r.irradiance * r.weight;
                for (k, g) in r.geometry {
                    match c.geometry.iter_mut().find(|x| x.0 == k) {
                        Some(x) => x.1 += g * r.weight,
                        None => c.geometry.push((k, g * r.weight)),
                    }
                }
                for (k, v) in r.noise {
                    match c.noise.iter_mut().find(|x| x.0 == k) {
                        Some(x) => x.1 += v * r.weight * r.weight,
                        None => c.noise.push((k, v * r.weight * r.weight)),
                    }
                }
            }
            *rows = cells
                .into_values()
                .filter(|c| c.0.weight > 0.0)
                .map(|(mut c, halves, _)| {
                    if halves.iter().all(|h| h.0 > 0.0) {
                        c.halves = Some(halves.map(|(w, g)| g.into_iter().map(|(k, x)| (k, x / w)).collect()));
                    }
                    c.radiance /= c.weight;
                    c.irradiance /= c.weight;
                    for x in &mut c.geometry {
                        x.1 /= c.weight;
                    }
                    for x in &mut c.noise {
                        x.1 /= c.weight * c.weight;
                    }
                    c
                })
                .collect();
        }
        by_object.retain(|_, rows| rows.len() >= 2);
    }
    let mut rows: Vec<Row> = Vec::new();
    let all: f64 = by_object.values().flatten().map(|x| x.weight).sum();
    for (_, mut r) in by_object {
        let total: f64 = r.iter().map(|x| x.weight).sum();
        if total <= 0.0 {
            continue;
        }
        // Each object alike for unseen light (module docs), each square metre alike for
        // clipped emitters (their fit leans on a lamp's near surroundings, where small
        // objects stand).
        let norm = if clipped { all } else { total };
        for x in &mut r {
            x.weight /= norm;
        }
        rows.extend(r);
    }
    let objects = {
        let mut ids: Vec<u32> = rows.iter().map(|r| r.object).collect();
        ids.dedup();
        ids.len()
    };
    let mut balance = LightBalance {
        cells: rows.len(),
        objects,
        ..Default::default()
    };
    if clipped {
        // Every clipped emitter is reported, at its floor unless the fit moves it.
        balance.accepted = true;
        balance.emitters = columns
            .iter()
            .map(|&id| InferredEmitter {
                object: id,
                emission: floor_of(id),
                sigma: Rgb::ZERO,
                area: 0.0,
            })
            .collect();
        balance.unconstrained = columns.clone();
    }
    if objects == 0 || columns.is_empty() {
        if clipped {
            fill_areas(&mut balance.emitters, field, true);
        }
        return balance;
    }
    // Regions that enough of the fit reaches.
    let mut share = vec![0.0f64; columns.len()];
    for r in &rows {
        for &(k, g) in &r.geometry {
            share[k] += r.weight * g / pi;
        }
    }
    // A clipped emitter takes part wherever the fit reaches it at all: a small lamp
    // subtends little of any hemisphere, and its light is known to be there.
    let active: Vec<usize> = (0..columns.len())
        .filter(|&k| {
            if clipped {
                share[k] > 0.0
            } else {
                share[k] / objects as f64 >= opts.min_region_share
            }
        })
        .collect();
    balance.regions = active.len();
    if active.is_empty() {
        if clipped {
            fill_areas(&mut balance.emitters, field, true);
        }
        return balance;
    }
    let slot: BTreeMap<usize, usize> = active.iter().enumerate().map(|(i, &k)| (k, i)).collect();
    let kk = active.len();
    let old: Vec<DVec3> = active.iter().map(|&k| regions[&columns[k]].as_dvec3()).collect();
    // Clipped emitters: `L = floor + x`, the floor's light counted with the known light.
    let floor: Vec<DVec3> = active.iter().map(|&k| floor_of(columns[k]).as_dvec3()).collect();
    // The rows come grouped by object: each object's run of rows.
    let mut spans: Vec<std::ops::Range<usize>> = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        match spans.last_mut() {
            Some(s) if rows[s.start].object == r.object => s.end = i + 1,
            _ => spans.push(i..i + 1),
        }
    }
    let unbiased = !clipped && opts.unbiased;
    let systems: Vec<ChannelSystem> = (0..3)
        .map(|c| channel_system(&rows, &spans, &slot, &old, &floor, c, clipped, unbiased))
        .collect();
    // Objects weigh alike at first; unseen light reweighs them by their residual (module
    // docs, "Robust fit") and drops the regions it does not need ("Regions").
    let mut object_weight = vec![1.0f64; spans.len()];
    let mut mask = vec![true; kk];
    let mut fits: Vec<ChannelFit> = systems.iter().map(|s| s.fit(&object_weight, &mask)).collect();
    if unbiased {
        for _ in 0..opts.robust_iterations {
            let rms: Vec<f64> = (0..spans.len())
                .map(|s| {
                    (fits.iter().map(|f| f.per_object[s]).sum::<f64>() / 3.0)
                        .max(0.0)
                        .sqrt()
                })
                .collect();
            let mut sorted = rms.clone();
            sorted.sort_by(f64::total_cmp);
            let scale = sorted[sorted.len() / 2] * opts.robust_scale;
            if scale <= 0.0 {
                break;
            }
            let next: Vec<f64> = rms
                .iter()
                .map(|&r| if r > scale && r > 0.0 { (scale / r).powi(2) } else { 1.0 })
                .collect();
            let moved = next.iter().zip(&object_weight).any(|(a, b)| (a - b).abs() > 1e-3);
            object_weight = next;
            fits = systems.iter().map(|s| s.fit(&object_weight, &mask)).collect();
            if !moved {
                break;
            }
        }
        // Backward elimination: the lit region whose light the fit least needs is dropped
        // while its F statistic (its residual reduction per unknown over the residual per
        // degree of freedom) stays below `min_region_f`.
        loop {
            let (rss, s2) = residual_variance(&fits, rows.len(), objects);
            let lit: Vec<usize> = (0..kk)
                .filter(|&j| mask[j] && fits.iter().any(|f| f.l[j] > 0.0))
                .collect();
            if lit.len() < 2 || s2 <= 0.0 {
                break;
            }
            let weakest = lit
                .iter()
                .map(|&j| {
                    let mut m = mask.clone();
                    m[j] = false;
                    let without: Vec<ChannelFit> = systems.iter().map(|s| s.fit(&object_weight, &m)).collect();
                    let dropped = fits.iter().filter(|f| f.l[j] > 0.0).count().max(1) as f64;
                    let f = (without.iter().map(|f| f.rss).sum::<f64>() - rss) / dropped / s2;
                    (f, j, without)
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            // Hysteresis, as for the gain: a region the previous iterate left dark among lit
            // ones needs twice the F statistic to stay, one it lit half.
            let threshold = |j: usize| {
                if old[j].max_element() > 0.0 {
                    0.5 * opts.min_region_f
                } else if old.iter().any(|x| x.max_element() > 0.0) {
                    2.0 * opts.min_region_f
                } else {
                    opts.min_region_f
                }
            };
            match weakest {
                Some((f, j, without)) if f < threshold(j) => {
                    mask[j] = false;
                    fits = without;
                }
                _ => break,
            }
        }
    }
    let mut emission = vec![DVec3::ZERO; kk];
    let mut sigma = vec![DVec3::ZERO; kk];
    let rss0: f64 = fits.iter().map(|f| f.rss0).sum();
    let (rss1, s2) = residual_variance(&fits, rows.len(), objects);
    let unknowns: usize = fits.iter().map(|f| f.unknowns()).sum();
    for (c, f) in fits.iter().enumerate() {
        for (e, l) in emission.iter_mut().zip(&f.l) {
            e[c] = *l;
        }
    }
    for (c, f) in fits.iter().enumerate() {
        let act: Vec<usize> = (0..kk).filter(|&j| f.l[j] > 0.0).collect();
        if let Some(inv) = inverse(&f.h, kk, &act) {
            for (x, &j) in act.iter().enumerate() {
                sigma[j][c] = (s2 * inv[x * act.len() + x]).max(0.0).sqrt();
            }
        }
    }
    balance.gain = if rss0 > 0.0 { ((rss0 - rss1) / rss0) as f32 } else { 0.0 };
    balance.f_statistic = if unknowns > 0 && s2 > 0.0 {
        (((rss0 - rss1) / unknowns as f64) / s2) as f32
    } else {
        0.0
    };
    // The inferred light's share of each fitted element's irradiance.
    let (mut num, mut den) = (0.0f64, 0.0f64);
    let mut per_object: BTreeMap<u32, (f64, f64)> = BTreeMap::new();
    for r in &rows {
        let mut extra = DVec3::ZERO;
        let mut before = DVec3::ZERO;
        for &(k, g) in &r.geometry {
            if let Some(&j) = slot.get(&k) {
                extra += (emission[j] + floor[j]) * g;
                before += old[j] * g;
            }
        }
        let known = (r.irradiance - before).max(DVec3::ZERO);
        let y_extra = luminance(extra.as_vec3()) as f64;
        let y_total = luminance((known + extra).as_vec3()) as f64;
        if y_total > 0.0 {
            num += r.weight * y_extra / y_total;
            den += r.weight;
            let o = per_object.entry(r.object).or_default();
            o.0 += r.weight * y_extra / y_total;
            o.1 += r.weight;
        }
    }
    balance.object_shares = per_object
        .into_iter()
        .filter(|(_, (_, w))| *w > 0.0)
        .map(|(id, (s, w))| (id, (s / w).clamp(0.0, 1.0) as f32))
        .collect();
    balance.unexplained = if den > 0.0 {
        (num / den).clamp(0.0, 1.0) as f32
    } else {
        0.0
    };
    // Light the previous iterate accepted is kept down to `keep_gain`: the fills it lights
    // move the residual, and a fixed point must not flip between accepting and rejecting
    // light whose gain sits near `min_gain`.
    let min_gain = if regions.values().any(|l| l.max_element() > 0.0) {
        opts.keep_gain.min(opts.min_gain)
    } else {
        opts.min_gain
    };
    if clipped {
        for (j, &k) in active.iter().enumerate() {
            let id = columns[k];
            if let Some(x) = balance.emitters.iter_mut().find(|x| x.object == id) {
                x.emission = (emission[j] + floor[j]).as_vec3();
                x.sigma = sigma[j].as_vec3();
            }
        }
        // Constrained: every channel's emission moved off its floor with a finite sigma.
        let moved: Vec<u32> = active
            .iter()
            .enumerate()
            .filter(|&(j, _)| (0..3).all(|c| emission[j][c] > 0.0 && sigma[j][c] > 0.0))
            .map(|(_, &k)| columns[k])
            .collect();
        balance.unconstrained.retain(|id| !moved.contains(id));
        fill_areas(&mut balance.emitters, field, true);
        return balance;
    }
    balance.accepted =
        opts.enabled && unknowns > 0 && balance.gain as f64 >= min_gain && balance.f_statistic as f64 >= opts.min_f;
    if balance.accepted {
        balance.emitters = (0..kk)
            .filter(|&j| emission[j].max_element() > 0.0)
            .map(|j| InferredEmitter {
                object: columns[active[j]],
                emission: emission[j].as_vec3(),
                sigma: sigma[j].as_vec3(),
                area: 0.0,
            })
            .collect();
        fill_areas(&mut balance.emitters, field, false);
    }
    balance
}

/// Reliabilities (the least share of `M^T M` that the split-half estimate holds, module docs
/// "Noise") at and below which the fit solves with `M^T M`, and from which with the
/// split-half estimate alone; linear between.
const RELIABILITY: (f64, f64) = (0.25, 0.5);

/// The largest `r` in `[-1, 1]` with `split - r full` positive definite over the indices
/// `act` (the least generalised eigenvalue, by bisection); -1 when even that fails.
fn reliability(split: &[f64], full: &[f64], n: usize, act: &[usize]) -> f64 {
    let pd = |r: f64| {
        let m: Vec<f64> = split.iter().zip(full).map(|(s, f)| s - r * f).collect();
        positive_definite(&m, n, act)
    };
    let (mut lo, mut hi) = (-1.0f64, 1.0f64);
    if !pd(lo) {
        return lo;
    }
    if pd(hi) {
        return hi;
    }
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if pd(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// One channel of the fit's least-squares problem, per object (its run of rows): the pieces
/// of the normal equations of `min |q + M L|^2` once its albedo is eliminated.
struct ChannelSystem {
    kk: usize,
    clipped: bool,
    /// Per object, `M^T M` (`kk x kk`, row-major).
    full: Vec<Vec<f64>>,
    /// Per object, the estimate of the noise-free `M^T M` the solve uses: from the two
    /// halves of each cell (unseen light), `M^T M` itself (clipped emitters, corrected by
    /// `correction`).
    split: Vec<Vec<f64>>,
    /// Per object, `M^T q`.
    g: Vec<Vec<f64>>,
    /// Per object, `|q|^2`.
    q2: Vec<f64>,
    /// Clipped emitters: the expected inflation of the diagonal by the unit gathers' noise.
    correction: Vec<f64>,
}

/// A solve of one [`ChannelSystem`].
struct ChannelFit {
    /// Light per region column (zero where masked out).
    l: Vec<f64>,
    /// The matrix solved with (its inverse gives the sigmas).
    h: Vec<f64>,
    /// Weighted residual sum of squares without and with the light.
    rss0: f64,
    rss: f64,
    /// Per object, its residual sum of squares with the light (unweighted).
    per_object: Vec<f64>,
}

impl ChannelFit {
    fn unknowns(&self) -> usize {
        self.l.iter().filter(|x| **x > 0.0).count()
    }
}

/// The three channels' residual sum of squares and its variance per degree of freedom
/// (`cells` rows per channel, one albedo per object and channel, the active unknowns).
fn residual_variance(fits: &[ChannelFit], cells: usize, objects: usize) -> (f64, f64) {
    let rss: f64 = fits.iter().map(|f| f.rss).sum();
    let unknowns: usize = fits.iter().map(|f| f.unknowns()).sum();
    let dof = (3 * cells).saturating_sub(3 * objects + unknowns).max(1) as f64;
    (rss, rss / dof)
}

/// The system of channel `c`: rows scaled by their gathered irradiance and projected, per
/// object, orthogonally to its radiance column; the `unbiased` fit's also from each half
/// of their cells.
#[allow(clippy::too_many_arguments)]
fn channel_system(
    rows: &[Row],
    spans: &[std::ops::Range<usize>],
    slot: &BTreeMap<usize, usize>,
    old: &[DVec3],
    floor: &[DVec3],
    c: usize,
    clipped: bool,
    unbiased: bool,
) -> ChannelSystem {
    let pi = std::f64::consts::PI;
    let kk = old.len();
    let n = rows.len();
    let mut q = vec![0.0f64; n];
    let mut m = vec![0.0f64; n * kk];
    let mut halves = [vec![0.0f64; n * kk], vec![0.0f64; n * kk]];
    let mut has_halves = vec![false; n];
    let mut a = vec![0.0f64; n];
    for (i, r) in rows.iter().enumerate() {
        let sw = r.weight.sqrt() / r.irradiance[c];
        let mut b = r.irradiance[c];
        for &(k, g) in &r.geometry {
            if let Some(&j) = slot.get(&k) {
                b -= g * (old[j][c] - floor[j][c]);
                m[i * kk + j] = sw * g;
            }
        }
        if let Some(h) = r.halves.as_ref().filter(|_| unbiased) {
            has_halves[i] = true;
            for (half, geometry) in halves.iter_mut().zip(h) {
                for &(k, g) in geometry {
                    if let Some(&j) = slot.get(&k) {
                        half[i * kk + j] = sw * g;
                    }
                }
            }
        }
        q[i] = sw * b;
        a[i] = sw * pi * r.radiance[c];
    }
    let mut sys = ChannelSystem {
        kk,
        clipped,
        full: Vec::with_capacity(spans.len()),
        split: Vec::with_capacity(spans.len()),
        g: Vec::with_capacity(spans.len()),
        q2: Vec::with_capacity(spans.len()),
        correction: vec![0.0f64; kk],
    };
    for span in spans {
        // |a|^2 over the object's rows: the norm its projection divides by.
        let aa: f64 = a[span.clone()].iter().map(|x| x * x).sum();
        if aa > 0.0 {
            let project = |v: &mut [f64], stride: usize, j: usize| {
                let dot: f64 = span.clone().map(|i| a[i] * v[i * stride + j]).sum::<f64>() / aa;
                for i in span.clone() {
                    v[i * stride + j] -= a[i] * dot;
                }
            };
            project(&mut q, 1, 0);
            for j in 0..kk {
                project(&mut m, kk, j);
                for half in halves.iter_mut() {
                    project(half, kk, j);
                }
            }
        }
        let mut full = vec![0.0f64; kk * kk];
        let mut split = vec![0.0f64; kk * kk];
        let mut g = vec![0.0f64; kk];
        for i in span.clone() {
            let row = &m[i * kk..(i + 1) * kk];
            let (ha, hb) = if has_halves[i] {
                (&halves[0][i * kk..(i + 1) * kk], &halves[1][i * kk..(i + 1) * kk])
            } else {
                (row, row)
            };
            for j in 0..kk {
                g[j] += row[j] * q[i];
                for l in 0..kk {
                    full[j * kk + l] += row[j] * row[l];
                    split[j * kk + l] += 0.5 * (ha[j] * hb[l] + hb[j] * ha[l]);
                }
            }
            // Clipped emitters: a noisy unit gather inflates the diagonal of M^T M by its
            // noise variance (scaled like the row, shrunk by the projection).
            if clipped {
                let r = &rows[i];
                let sw2 = r.weight / (r.irradiance[c] * r.irradiance[c]);
                let keep = if aa > 0.0 { 1.0 - a[i] * a[i] / aa } else { 1.0 };
                for &(k, v) in &r.noise {
                    if let Some(&j) = slot.get(&k) {
                        sys.correction[j] += sw2 * v * keep;
                    }
                }
            }
        }
        sys.q2.push(q[span.clone()].iter().map(|x| x * x).sum());
        sys.full.push(full);
        sys.split.push(if clipped { Vec::new() } else { split });
        sys.g.push(g);
    }
    sys
}

impl ChannelSystem {
    /// The non-negative light over the unmasked columns, objects weighted by `weight`.
    fn fit(&self, weight: &[f64], mask: &[bool]) -> ChannelFit {
        let kk = self.kk;
        let sum = |parts: &[Vec<f64>], len: usize| -> Vec<f64> {
            let mut out = vec![0.0f64; len];
            for (p, w) in parts.iter().zip(weight) {
                for (o, x) in out.iter_mut().zip(p) {
                    *o += w * x;
                }
            }
            out
        };
        let full = sum(&self.full, kk * kk);
        let mut g = sum(&self.g, kk);
        let mut h = if self.clipped {
            // The expected inflation is taken out, at most 0.9 of the diagonal so that the
            // system stays positive definite (on the LDR zoo a cap of half moved only z10,
            // whose lamp it left at 64 % of its radiance, 85 % with 0.9).
            let mut h = full.clone();
            for j in 0..kk {
                h[j * kk + j] -= self.correction[j].min(0.9 * h[j * kk + j]);
            }
            h
        } else {
            // The split-half estimate, blended towards M^T M by its reliability (module docs,
            // "Noise").
            let split = sum(&self.split, kk * kk);
            let act: Vec<usize> = (0..kk).filter(|&j| mask[j]).collect();
            let r = reliability(&split, &full, kk, &act);
            let lambda = ((r - RELIABILITY.0) / (RELIABILITY.1 - RELIABILITY.0)).clamp(0.0, 1.0);
            split
                .iter()
                .zip(&full)
                .map(|(s, f)| lambda * s + (1.0 - lambda) * f)
                .collect()
        };
        for j in 0..kk {
            if !mask[j] {
                g[j] = 0.0;
                for l in 0..kk {
                    h[j * kk + l] = 0.0;
                    h[l * kk + j] = 0.0;
                }
            }
        }
        let l = nonnegative_least_squares(&h, &g, kk);
        let residual = |q2: f64, g: &[f64], hm: &[f64]| -> f64 {
            let mut r2 = q2;
            for j in 0..kk {
                r2 += 2.0 * g[j] * l[j];
                for k in 0..kk {
                    r2 += l[j] * hm[j * kk + k] * l[k];
                }
            }
            r2.max(0.0)
        };
        let per_object: Vec<f64> = (0..self.q2.len())
            .map(|s| residual(self.q2[s], &self.g[s], &self.full[s]))
            .collect();
        let rss0: f64 = self.q2.iter().zip(weight).map(|(q, w)| q * w).sum();
        let rss = if self.clipped {
            residual(rss0, &g, &h)
        } else {
            per_object.iter().zip(weight).map(|(r, w)| r * w).sum()
        };
        ChannelFit {
            l,
            h,
            rss0,
            rss,
            per_object,
        }
    }
}

/// Whether `H` (`n x n`, row-major) restricted to the indices `act` is positive definite
/// (a Cholesky factorisation succeeds).
fn positive_definite(h: &[f64], n: usize, act: &[usize]) -> bool {
    let m = act.len();
    let mut lower = vec![0.0f64; m * m];
    for i in 0..m {
        for j in 0..=i {
            let mut s = h[act[i] * n + act[j]];
            for k in 0..j {
                s -= lower[i * m + k] * lower[j * m + k];
            }
            if i == j {
                if s <= 0.0 {
                    return false;
                }
                lower[i * m + i] = s.sqrt();
            } else {
                lower[i * m + j] = s / lower[j * m + j];
            }
        }
    }
    true
}

/// Sets each emitter's area: its object's elements (all of them when `whole`, else the
/// unobserved ones).
pub(super) fn fill_areas(emitters: &mut [InferredEmitter], field: &RadianceField, whole: bool) {
    let el = field.elements();
    for x in emitters.iter_mut() {
        x.area = (0..el.len() as u32)
            .filter(|&e| el.object(e) == x.object && (whole || !field.is_observed(e)))
            .map(|e| el.area(e) as f64)
            .sum();
    }
}

/// `argmin_{x >= 0} x^T H x + 2 g^T x` for a positive semi-definite `H` (`n x n`, row-major),
/// by projected coordinate descent (exact per coordinate; converges for convex problems).
fn nonnegative_least_squares(h: &[f64], g: &[f64], n: usize) -> Vec<f64> {
    let mut x = vec![0.0f64; n];
    for _ in 0..500 {
        let mut moved = 0.0f64;
        for j in 0..n {
            let d = h[j * n + j];
            if d <= 0.0 {
                continue;
            }
            let mut grad = g[j];
            for k in 0..n {
                if k != j {
                    grad += h[j * n + k] * x[k];
                }
            }
            let next = (-grad / d).max(0.0);
            moved = moved.max((next - x[j]).abs() * d.sqrt());
            x[j] = next;
        }
        if moved < 1e-12 {
            break;
        }
    }
    x
}

/// The inverse of `H` restricted to the indices `act` (row-major, `act.len()` squared), by
/// Gauss-Jordan elimination with partial pivoting; `None` when singular.
fn inverse(h: &[f64], n: usize, act: &[usize]) -> Option<Vec<f64>> {
    let m = act.len();
    if m == 0 {
        return None;
    }
    let mut a = vec![0.0f64; m * 2 * m];
    for (r, &i) in act.iter().enumerate() {
        for (c, &j) in act.iter().enumerate() {
            a[r * 2 * m + c] = h[i * n + j];
        }
        a[r * 2 * m + m + r] = 1.0;
    }
    for col in 0..m {
        let piv = (col..m).max_by(|&x, &y| {
            a[x * 2 * m + col]
                .abs()
                .partial_cmp(&a[y * 2 * m + col].abs())
                .unwrap_or(std::cmp::Ordering::Equal)
        })?;
        if a[piv * 2 * m + col].abs() < 1e-300 {
            return None;
        }
        for k in 0..2 * m {
            a.swap(col * 2 * m + k, piv * 2 * m + k);
        }
        let p = a[col * 2 * m + col];
        for k in 0..2 * m {
            a[col * 2 * m + k] /= p;
        }
        for r in 0..m {
            if r != col {
                let f = a[r * 2 * m + col];
                if f != 0.0 {
                    for k in 0..2 * m {
                        a[r * 2 * m + k] -= f * a[col * 2 * m + k];
                    }
                }
            }
        }
    }
    Some(
        (0..m)
            .flat_map(|r| (0..m).map(move |c| (r, c)))
            .map(|(r, c)| a[r * 2 * m + m + c])
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nnls_matches_a_hand_solved_problem() {
        // min x^T H x + 2 g^T x with H = [[2, 1], [1, 2]], g = [-3, 1]: the unconstrained
        // minimum (5/3, -4/3) has x2 < 0; with x2 = 0, x1 = 3/2.
        let x = nonnegative_least_squares(&[2.0, 1.0, 1.0, 2.0], &[-3.0, 1.0], 2);
        assert!((x[0] - 1.5).abs() < 1e-9 && x[1] == 0.0, "{x:?}");
        let inv = inverse(&[2.0, 1.0, 1.0, 2.0], 2, &[0, 1]).unwrap();
        let want = [2.0 / 3.0, -1.0 / 3.0, -1.0 / 3.0, 2.0 / 3.0];
        assert!(inv.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12), "{inv:?}");
    }

    #[test]
    fn positive_definiteness_of_hand_made_matrices() {
        assert!(positive_definite(&[2.0, 1.0, 1.0, 2.0], 2, &[0, 1]));
        // Eigenvalues 3 and -1.
        assert!(!positive_definite(&[1.0, 2.0, 2.0, 1.0], 2, &[0, 1]));
        // Restricted to its first index, the indefinite matrix is positive.
        assert!(positive_definite(&[1.0, 2.0, 2.0, 1.0], 2, &[0]));
    }

    /// Rows of two diffuse objects lit by known light `b` and one region of radiance 5 whose
    /// geometry factors are observed with noise (two independent halves per cell, each of
    /// standard deviation 0.35 of the factor): the products of the halves recover the light
    /// (within 12 %: their own noise); `M^T M` of the noisy factors shrinks it to about 70 %.
    #[test]
    fn the_halves_undo_the_shrinkage_of_noisy_geometry_factors() {
        let pi = std::f64::consts::PI;
        let mut rng = crate::rng::Pcg32::new(7, 1);
        let mut uniform = || rng.next_f64();
        let light = 5.0;
        let albedos = [0.5, 0.3];
        let cells = 4000;
        let mut rows = Vec::new();
        let mut plain = Vec::new();
        for (o, rho) in albedos.iter().enumerate() {
            for _ in 0..cells {
                let g = pi * (0.02 + 0.08 * uniform());
                let b = 1.0 + uniform();
                // Uniform noise of standard deviation 0.35 g (half-width 0.35 g sqrt 3).
                let mut noisy = || g * (1.0 + 0.35 * 3f64.sqrt() * (2.0 * uniform() - 1.0));
                let (ga, gb) = (noisy(), noisy());
                let g_obs = 0.5 * (ga + gb);
                let radiance = rho * (b + g * light) / pi;
                let row = Row {
                    object: o as u32,
                    centre: glam::Vec3::ZERO,
                    weight: 1.0 / cells as f64,
                    radiance: DVec3::splat(radiance),
                    irradiance: DVec3::splat(b),
                    geometry: vec![(0, g_obs)],
                    halves: Some([vec![(0, ga)], vec![(0, gb)]]),
                    noise: Vec::new(),
                };
                plain.push(Row {
                    halves: None,
                    ..row.clone()
                });
                rows.push(row);
            }
        }
        let spans = vec![0..cells, cells..2 * cells];
        let slot: BTreeMap<usize, usize> = [(0, 0)].into_iter().collect();
        let solve = |rows: &[Row]| {
            channel_system(rows, &spans, &slot, &[DVec3::ZERO], &[DVec3::ZERO], 0, false, true)
                .fit(&[1.0, 1.0], &[true])
                .l[0]
        };
        let (split, full) = (solve(&rows), solve(&plain));
        assert!((split / light - 1.0).abs() < 0.12, "halves: {split}");
        assert!(full / light < 0.8, "plain M^T M: {full}");
    }
}
