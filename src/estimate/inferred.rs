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
//! **Accepted only when the data ask for it.** Texture, glossiness the robust diffuse
//! estimate kept and Monte Carlo noise also make an object's elements disagree, but not in
//! the pattern of a region's geometry factors. The inferred light is accepted when it
//! removes at least [`InferOptions::min_gain`] of the residual sum of squares *and* its
//! F statistic (the reduction per unknown against the remaining residual per degree of
//! freedom) exceeds [`InferOptions::min_f`] (an iterate of the fixed point that follows
//! one which accepted light keeps it down to [`InferOptions::keep_gain`]). Uncertainties are the least-squares ones
//! (`s^2 (M^T M)^-1` over the active unknowns); regions that the solve cannot tell apart
//! (a ceiling's unseen part and a panel in it) share their light between them with large
//! sigmas, while their total power stays determined.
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
struct Row {
    object: u32,
    centre: glam::Vec3,
    weight: f64,
    radiance: DVec3,
    irradiance: DVec3,
    /// `(region column, G)` pairs.
    geometry: Vec<(usize, f64)>,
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
            noise,
        });
    }
    by_object.retain(|_, rows| rows.len() >= opts.min_elements.max(2));
    // Rows summed over cells of `cell_size`: the model is linear, so a weighted sum of its
    // equations is one, with the geometry factors' sampling noise averaged.
    let cell_size = opts.cell_size;
    if cell_size > 0.0 {
        for rows in by_object.values_mut() {
            let mut cells: BTreeMap<[i32; 3], Row> = BTreeMap::new();
            for r in rows.drain(..) {
                let key = (r.centre / cell_size).floor().as_ivec3().to_array();
                let c = cells.entry(key).or_insert_with(|| Row {
                    object: r.object,
                    centre: r.centre,
                    weight: 0.0,
                    radiance: DVec3::ZERO,
                    irradiance: DVec3::ZERO,
                    geometry: Vec::new(),
                    noise: Vec::new(),
                });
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
                .filter(|c| c.weight > 0.0)
                .map(|mut c| {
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
    let mut emission = vec![DVec3::ZERO; kk];
    let mut sigma = vec![DVec3::ZERO; kk];
    let (mut rss0, mut rss1, mut unknowns) = (0.0f64, 0.0f64, 0usize);
    let mut per_channel = Vec::with_capacity(3);
    // The rows come grouped by object: each object's run of rows.
    let mut spans: Vec<std::ops::Range<usize>> = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        match spans.last_mut() {
            Some(s) if rows[s.start].object == r.object => s.end = i + 1,
            _ => spans.push(i..i + 1),
        }
    }
    for c in 0..3 {
        // Scaled rows: q (the known light's part) and M (the regions' geometry), projected
        // per object orthogonally to its radiance column.
        let mut q = vec![0.0f64; rows.len()];
        let mut m = vec![0.0f64; rows.len() * kk];
        let mut a = vec![0.0f64; rows.len()];
        for (i, r) in rows.iter().enumerate() {
            let s = r.irradiance[c];
            let sw = r.weight.sqrt() / s;
            let mut b = r.irradiance[c];
            for &(k, g) in &r.geometry {
                if let Some(&j) = slot.get(&k) {
                    b -= g * (old[j][c] - floor[j][c]);
                    m[i * kk + j] = sw * g;
                }
            }
            q[i] = sw * b;
            a[i] = sw * pi * r.radiance[c];
        }
        // |a|^2 over each object's rows: the norm its projection divides by.
        let norms: Vec<f64> = spans.iter().map(|s| a[s.clone()].iter().map(|x| x * x).sum()).collect();
        for (span, &aa) in spans.iter().zip(&norms) {
            if aa > 0.0 {
                let dot: f64 = span.clone().map(|i| a[i] * q[i]).sum::<f64>() / aa;
                for i in span.clone() {
                    q[i] -= a[i] * dot;
                }
                for j in 0..kk {
                    let dot: f64 = span.clone().map(|i| a[i] * m[i * kk + j]).sum::<f64>() / aa;
                    for i in span.clone() {
                        m[i * kk + j] -= a[i] * dot;
                    }
                }
            }
        }
        // Normal equations of min |q + M L|^2, L >= 0.
        let mut h = vec![0.0f64; kk * kk];
        let mut g = vec![0.0f64; kk];
        for i in 0..rows.len() {
            let row = &m[i * kk..(i + 1) * kk];
            for j in 0..kk {
                if row[j] == 0.0 {
                    continue;
                }
                g[j] += row[j] * q[i];
                for l in 0..kk {
                    h[j * kk + l] += row[j] * row[l];
                }
            }
        }
        // Errors in variables: a noisy geometry factor inflates the diagonal of M^T M by its
        // noise variance (scaled like the row, shrunk by the projection) and pulls the
        // light towards zero; that expected inflation is taken out (at most 0.9 of the
        // diagonal, so that the system stays positive definite; on the LDR zoo a cap of
        // half moved only z10, whose lamp it left at 64 % of its radiance, 85 % with 0.9).
        if clipped {
            let mut correction = vec![0.0f64; kk];
            for (span, &aa) in spans.iter().zip(&norms) {
                for i in span.clone() {
                    let r = &rows[i];
                    let sw2 = r.weight / (r.irradiance[c] * r.irradiance[c]);
                    let keep = if aa > 0.0 { 1.0 - a[i] * a[i] / aa } else { 1.0 };
                    for &(k, v) in &r.noise {
                        if let Some(&j) = slot.get(&k) {
                            correction[j] += sw2 * v * keep;
                        }
                    }
                }
            }
            for j in 0..kk {
                h[j * kk + j] -= correction[j].min(0.9 * h[j * kk + j]);
            }
        }
        let q2: f64 = q.iter().map(|x| x * x).sum();
        let l = nonnegative_least_squares(&h, &g, kk);
        let mut r2 = q2;
        for j in 0..kk {
            r2 += 2.0 * g[j] * l[j];
            for k in 0..kk {
                r2 += l[j] * h[j * kk + k] * l[k];
            }
        }
        let r2 = r2.max(0.0);
        rss0 += q2;
        rss1 += r2;
        unknowns += l.iter().filter(|x| **x > 0.0).count();
        for j in 0..kk {
            emission[j][c] = l[j];
        }
        per_channel.push((h, l, r2));
    }
    let dof = (3 * rows.len()).saturating_sub(3 * objects + unknowns).max(1) as f64;
    let s2 = rss1 / dof;
    for (c, (h, l, _)) in per_channel.iter().enumerate() {
        let act: Vec<usize> = (0..kk).filter(|&j| l[j] > 0.0).collect();
        if let Some(inv) = inverse(h, kk, &act) {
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
}
