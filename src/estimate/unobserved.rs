//! Unobserved surfaces: their light estimated instead of treated as black, and the albedo
//! estimated with it, by a short fixed point.
//!
//! Real captures leave holes (ceilings are rarely scanned, backs of furniture never), yet
//! those surfaces light everything else. Their radiance is solved for with the radiosity
//! step of [`IrradianceOperator::gather_filled`], object by object ([`fill_for`]):
//! - an object with an albedo estimate (from its observed elements) reflects:
//!   `L = rho_object / pi E(element)`, with `E` gathered from the element's own cached rays,
//!   so a partly seen ceiling is bright above the lit floor and dark in its corners. The
//!   `rho_object` of the fill is the object's *reflectance* `pi sum w L_mean / sum w E`
//!   over its observed elements (the weights of [`estimate_albedo`]): with the mean
//!   observed radiance rather than the robust diffuse one, because what an unseen patch
//!   sends to others is all its light, highlights included, on average. For a Lambertian
//!   object it equals the albedo; for a glossy one it is the albedo plus the average lobe
//!   the views saw;
//! - an object never observed reflects with the *prior*: the observed-area-weighted mean
//!   albedo of the observed non-emitting objects ([`UnobservedOptions::default_albedo`]
//!   when there is none);
//! - an **emitter** (a candidate, apparent albedo above 1, or an object the albedo report
//!   finds an emitter by its bound) is not a reflector: its unobserved elements are given
//!   its mean observed radiance ([`Fill::Emit`]), i.e. the unseen part of a lamp or of a
//!   window seen over a fifth of its area is assumed to shine like the seen part. A
//!   reflection model would make it as dark as a wall, and an emitter's emission is not a
//!   function of its irradiance. This light is filled but known: the emitter test of
//!   [`estimate_albedo`] counts it with the observed light
//!   ([`ElementIrradiance::emitted_fill_irradiance`]);
//! - an object observed but without an albedo estimate (no element confident enough) keeps
//!   its mean observed radiance: data rather than a prior.
//!
//! **Fixed point.** The albedo of the observed objects depends on the filled light (it is
//! in their irradiance), and the fill depends on the albedo. [`solve_unobserved`] starts
//! with every partly observed object filled with its mean observed radiance and never
//! observed ones reflecting `default_albedo`, then repeats
//! up to [`UnobservedOptions::albedo_iterations`] times: estimate the albedo from the
//! gathered irradiance, re-derive the fills, re-solve; it stops once no fill albedo moves by
//! more than [`UnobservedOptions::tolerance`]. Everything happens inside one call, from the
//! current field and cached rays only, so the result does not depend on earlier calls
//! (how many snapshots were published). The coupling is weak where an object's observed
//! elements are lit mostly by observed surfaces (few iterations) and stronger where much of
//! every hemisphere is filled light (more iterations; [`UnobservedSolution::iterations`]).
//! Light inferred on unseen surfaces ([`super::inferred`]) is part of the fills, and the
//! solution reports the light its fills hold: the last solve's answer was gathered with the
//! previous iterate's light, and where the iteration stops at its limit without converging
//! (an object flipping between reflector and emitter candidate from one iterate to the
//! next) the two differ.
//!
//! **Confidence.** Filled light counts in [`ElementIrradiance::filled_fraction`], never in
//! the observed fraction that is the confidence of an element's albedo: an element lit
//! mostly by unobserved surfaces keeps a low confidence, and is left out of its object's
//! albedo below [`AlbedoOptions::min_confidence`].

use std::collections::{BTreeMap, BTreeSet};

use glam::{DVec3, Vec3};

use super::albedo::{confidence_taper, estimate_albedo, AlbedoOptions, AlbedoReport};
use super::inferred::{fill_areas, infer_light, solve_clipped_emission, InferOptions, InferredEmitter, LightBalance};
use super::irradiance::{ElementIrradiance, Fill, IrradianceOperator};
use super::radiance::{ObjectRadiance, RadianceField};
use crate::Rgb;

/// Settings of [`solve_unobserved`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnobservedOptions {
    /// Most albedo re-estimations of the fixed point (0: the fills are the initial ones).
    /// Default 8.
    pub albedo_iterations: u32,
    /// The fixed point stops early once no object's fill albedo moved by more than this
    /// (any channel) in an iteration (the solve is then repeated once with the final fills).
    /// Default 2e-3.
    pub tolerance: f32,
    /// Jacobi sweeps of the radiosity step per solve (light bounces between unobserved
    /// surfaces). Default 3.
    pub bounces: u32,
    /// Albedo of never-observed surfaces when no observed object has an albedo yet.
    /// Default 0.5.
    pub default_albedo: Rgb,
    /// The inference of light no frame saw ([`super::inferred`]), run at every iterate of
    /// the fixed point; accepted light fills its regions as [`Fill::Inferred`].
    pub infer: InferOptions,
    /// Albedo of never-observed ceilings (objects whose faces look down along the capture's
    /// up direction, when it is known), instead of the prior of the observed objects:
    /// painted ceilings are white or nearly so, and the prior (walls, floors, furniture) is
    /// far darker; a ceiling no frame saw still reflects much of the room's light back
    /// down. `None`: the prior. Default 0.8 grey.
    pub ceiling_albedo: Option<Rgb>,
}

impl Default for UnobservedOptions {
    fn default() -> Self {
        UnobservedOptions {
            albedo_iterations: 8,
            tolerance: 2e-3,
            bounces: 3,
            default_albedo: Rgb::splat(0.5),
            infer: InferOptions::default(),
            ceiling_albedo: Some(Rgb::splat(0.8)),
        }
    }
}

/// The result of [`solve_unobserved`].
#[derive(Clone, Debug)]
pub struct UnobservedSolution {
    /// Irradiance per element with the unobserved surfaces filled.
    pub irradiance: Vec<Option<ElementIrradiance>>,
    /// Albedo estimated from that irradiance (the last iterate of the fixed point).
    pub albedo: AlbedoReport,
    /// Per element, the radiance leaving its front: observed mean or filled; `None` when
    /// unknown.
    pub radiance: Vec<Option<Rgb>>,
    /// The fill used per object id (every object of the mesh appears).
    pub fills: BTreeMap<u32, Fill>,
    /// The albedo assumed for never-observed objects.
    pub prior: Rgb,
    /// Albedo re-estimations done (at most [`UnobservedOptions::albedo_iterations`]).
    pub iterations: u32,
    /// Whether the known light accounts for the observed radiance, and the light inferred
    /// where it does not (the last iterate's, [`infer_light`]).
    pub light: LightBalance,
    /// The never-observed ceilings filled with [`UnobservedOptions::ceiling_albedo`].
    pub assumed_ceilings: Vec<u32>,
    /// The emitters whose pixels clipped and their emission as solved from the light they
    /// cast ([`solve_clipped_emission`], the last iterate's); empty when nothing clipped.
    pub clipped: LightBalance,
    /// The clip-level floor of each clipped emitter's radiance.
    pub clipped_floors: BTreeMap<u32, Rgb>,
}

/// The fill of one object (module docs) given its radiance aggregate and, when it has an
/// albedo estimate, its fill reflectance and whether it is an emitter candidate.
pub fn fill_for(radiance: &ObjectRadiance, albedo: Option<(Rgb, bool)>, prior: Rgb) -> Fill {
    match (radiance.mean, albedo) {
        (None, _) => Fill::Reflect(prior),
        (Some(m), Some((_, true))) => Fill::Emit(m),
        (_, Some((rho, false))) => Fill::Reflect(rho),
        (Some(m), None) => Fill::Constant(m),
    }
}

/// The prior for never-observed objects: the observed-area-weighted mean albedo of the
/// non-emitting objects of `report`, or `default` when none has an albedo.
fn prior_albedo(report: &AlbedoReport, objects: &BTreeMap<u32, ObjectRadiance>, default: Rgb) -> Rgb {
    let (mut acc, mut area) = (DVec3::ZERO, 0.0f64);
    for (id, o) in &report.objects {
        if let (Some(a), false, Some(r)) = (o.albedo, o.fills_as_emitter(), objects.get(id)) {
            acc += a.as_dvec3() * r.observed_area;
            area += r.observed_area;
        }
    }
    if area > 0.0 {
        (acc / area).as_vec3()
    } else {
        default
    }
}

/// Irradiance and albedo with the unobserved surfaces' light solved for (module docs).
/// Unobserved elements need cached rays ([`IrradianceOperator::add_unobserved_elements`])
/// to be solved as reflectors; without them they keep their object's mean observed
/// radiance, or stay dark when the object was never observed.
pub fn solve_unobserved(
    op: &IrradianceOperator,
    field: &RadianceField,
    up: Option<Vec3>,
    albedo_opts: &AlbedoOptions,
    opts: &UnobservedOptions,
) -> UnobservedSolution {
    let objects = field.objects();
    let el = field.elements();
    // Objects no frame saw: the ceiling prior's candidates and the inference's regions.
    let never_observed: BTreeSet<u32> = objects
        .iter()
        .filter(|(_, o)| o.mean.is_none())
        .map(|(id, _)| *id)
        .collect();
    let ceilings = match (up, opts.ceiling_albedo) {
        (Some(up), Some(_)) => downward_facing(field, &never_observed, up),
        _ => BTreeSet::new(),
    };
    let ceiling = |id: &u32, f: Fill| match (f, opts.ceiling_albedo) {
        (Fill::Reflect(_), Some(rho)) if ceilings.contains(id) => Fill::Reflect(rho),
        (f, _) => f,
    };
    let mut prior = opts.default_albedo;
    // Emitters whose pixels clipped: radiance unknown, at least the clip level; solved at
    // every iterate from the light they cast.
    let floors = field.clipped_objects();
    let unit: BTreeMap<u32, Vec<(f64, f64)>> = floors.keys().map(|&id| (id, op.unit_irradiance(id))).collect();
    let mut fills: BTreeMap<u32, Fill> = objects
        .iter()
        .map(|(id, o)| {
            let f = match (floors.get(id), o.mean) {
                (Some(f), _) => Fill::Clipped(*f),
                (None, Some(m)) => Fill::Constant(m),
                (None, None) => Fill::Reflect(prior),
            };
            (*id, ceiling(id, f))
        })
        .collect();
    let partly_unseen: BTreeSet<u32> = (0..el.len() as u32)
        .filter(|&e| !field.is_observed(e))
        .map(|e| el.object(e))
        .collect();
    let any_unobserved = !partly_unseen.is_empty() || !floors.is_empty();
    // Clipped emitters and unseen light are solved apart: the plain fit of unseen light
    // beside them (`inferred` module docs, "Clipped emitters beside unseen light").
    let infer_opts = InferOptions {
        unbiased: opts.infer.unbiased && floors.is_empty(),
        ..opts.infer
    };
    let mut k = 0;
    let mut converged = false;
    loop {
        // Whether this iterate is the last is known before its gather: only the last one's
        // albedo is reported, and only it fits the gradient of `E` that the albedo takes
        // `E` at the observed points from (the fit costs about as much as the gather).
        let last = k >= opts.albedo_iterations || !any_unobserved || converged;
        let g = op.gather_filled(
            field,
            &|id| fills.get(&id).copied().unwrap_or(Fill::Unknown),
            opts.bounces,
            last,
        );
        let report = estimate_albedo(field, &g.irradiance, albedo_opts);
        let clipped = if floors.is_empty() {
            LightBalance::default()
        } else {
            let current: BTreeMap<u32, Rgb> = fills
                .iter()
                .filter_map(|(id, f)| match f {
                    Fill::Clipped(l) => Some((*id, *l)),
                    _ => None,
                })
                .collect();
            solve_clipped_emission(
                op,
                field,
                &g.irradiance,
                &report,
                &current,
                &floors,
                &unit,
                albedo_opts,
                &opts.infer,
            )
        };
        // The objects whose unseen part is a reflector may emit light no frame saw.
        let regions: BTreeMap<u32, Rgb> = fills
            .iter()
            .filter(|(id, _)| partly_unseen.contains(id))
            .filter(|(id, _)| opts.infer.partly_observed_regions || never_observed.contains(id))
            .filter_map(|(id, f)| match f {
                Fill::Reflect(_) => Some((*id, Rgb::ZERO)),
                Fill::Inferred { emission, .. } => Some((*id, *emission)),
                _ => None,
            })
            .collect();
        let mut light = infer_light(op, field, &g.irradiance, &report, &regions, albedo_opts, &infer_opts);
        let stop = last;
        if stop && !light.accepted && fills.values().any(|f| matches!(f, Fill::Inferred { .. })) {
            // The last iterate rejects the light an earlier one accepted: solve once more
            // without it, so that the solution never holds light it does not report.
            for f in fills.values_mut() {
                if let Fill::Inferred { albedo, .. } = *f {
                    *f = Fill::Reflect(albedo);
                }
            }
            converged = true;
            continue;
        }
        if stop {
            if light.accepted && !fills.values().any(|f| matches!(f, Fill::Inferred { .. })) {
                // Accepted by the last iterate only: not in the solution, so reported as
                // unexplained light, not as inferred light.
                light.accepted = false;
                light.emitters.clear();
            } else if light.accepted {
                report_light_in_use(&mut light, &fills, field);
            }
            return UnobservedSolution {
                irradiance: g.irradiance,
                albedo: report,
                radiance: g.radiance,
                fills,
                prior,
                iterations: k,
                light,
                assumed_ceilings: ceilings.iter().copied().collect(),
                clipped,
                clipped_floors: floors,
            };
        }
        let inferred: BTreeMap<u32, Rgb> = light.emitters.iter().map(|x| (x.object, x.emission)).collect();
        let clipped_emission: BTreeMap<u32, Rgb> = clipped.emitters.iter().map(|x| (x.object, x.emission)).collect();
        prior = prior_albedo(&report, &objects, opts.default_albedo);
        let refl = reflectance(field, &g.irradiance, albedo_opts);
        let next: BTreeMap<u32, Fill> = objects
            .iter()
            .map(|(id, o)| {
                let a = report.objects.get(id).and_then(|a| {
                    let rho = a.albedo.and(refl.get(id).copied());
                    rho.map(|rho| (rho, a.fills_as_emitter()))
                });
                if let Some(l) = clipped_emission.get(id) {
                    return (*id, Fill::Clipped(*l));
                }
                let f = match (ceiling(id, fill_for(o, a, prior)), inferred.get(id)) {
                    (Fill::Reflect(albedo), Some(&emission)) => Fill::Inferred { albedo, emission },
                    (f, _) => f,
                };
                (*id, f)
            })
            .collect();
        let close = |x: Rgb, y: Rgb, rel: f32| (x - y).abs().max_element() <= opts.tolerance.max(rel * y.max_element());
        converged = next.iter().all(|(id, f)| match (f, fills.get(id)) {
            (Fill::Reflect(x), Some(Fill::Reflect(y))) => close(*x, *y, 0.0),
            (
                Fill::Inferred {
                    albedo: x,
                    emission: lx,
                },
                Some(Fill::Inferred {
                    albedo: y,
                    emission: ly,
                }),
            ) => close(*x, *y, 0.0) && close(*lx, *ly, 0.01),
            (Fill::Clipped(x), Some(Fill::Clipped(y))) => close(*x, *y, 0.01),
            (f, g) => Some(f) == g,
        });
        fills = next;
        k += 1;
    }
}

/// Makes `light` report the inferred light that the solution's `fills` hold: the last
/// solve's answer was gathered with the previous iterate's light, and differs from it by
/// the iteration's tolerance once converged, by more when it stopped at its limit. An
/// object lit in `fills` that the last solve left dark is reported with sigma zero.
fn report_light_in_use(light: &mut LightBalance, fills: &BTreeMap<u32, Fill>, field: &RadianceField) {
    let in_use = |id: u32| match fills.get(&id) {
        Some(Fill::Inferred { emission, .. }) => Some(*emission),
        _ => None,
    };
    light.emitters.retain_mut(|x| match in_use(x.object) {
        Some(emission) => {
            x.emission = emission;
            true
        }
        None => false,
    });
    let reported = light.emitters.len();
    for &id in fills.keys() {
        match in_use(id) {
            Some(emission)
                if emission.max_element() > 0.0 && !light.emitters[..reported].iter().any(|x| x.object == id) =>
            {
                light.emitters.push(InferredEmitter {
                    object: id,
                    emission,
                    sigma: Rgb::ZERO,
                    area: 0.0,
                })
            }
            _ => {}
        }
    }
    fill_areas(&mut light.emitters[reported..], field, false);
    light.emitters.sort_by_key(|x| x.object);
}

/// The objects of `among` whose faces look down along `up`: the area-weighted sum of their
/// face normals within about 25 degrees of `-up` and at least 0.9 of their area (a flat,
/// downward-facing surface, not a box whose normals cancel). Among the never-observed
/// objects: ceilings no frame saw.
fn downward_facing(field: &RadianceField, among: &BTreeSet<u32>, up: Vec3) -> BTreeSet<u32> {
    let el = field.elements();
    let mut normal: BTreeMap<u32, (Vec3, f32)> = BTreeMap::new();
    for e in (0..el.len() as u32).filter(|&e| among.contains(&el.object(e))) {
        let s = normal.entry(el.object(e)).or_insert((Vec3::ZERO, 0.0));
        s.0 += el.normal(e) * el.area(e);
        s.1 += el.area(e);
    }
    normal
        .into_iter()
        .filter(|(_, (n, area))| *area > 0.0 && n.dot(up) < -0.9 * area)
        .map(|(id, _)| id)
        .collect()
}

/// Per object, the reflectance of its observed elements for filling: `pi sum w L / sum w E`
/// with `L` the elements' *mean* observed radiance (all the light they send out, diffuse and
/// view-dependent alike, averaged over the views) and the weights of [`estimate_albedo`].
fn reflectance(
    field: &RadianceField,
    irradiance: &[Option<ElementIrradiance>],
    opts: &AlbedoOptions,
) -> BTreeMap<u32, Rgb> {
    let el = field.elements();
    let mut acc: BTreeMap<u32, (DVec3, DVec3)> = BTreeMap::new();
    for e in 0..el.len() as u32 {
        let (Some(l), Some(Some(g))) = (field.mean(e), irradiance.get(e as usize)) else {
            continue;
        };
        let taper = confidence_taper(g.observed_fraction, opts);
        if taper <= 0.0 {
            continue;
        }
        let w = el.area(e) as f64 * g.observed_fraction as f64 * taper;
        let s = acc.entry(el.object(e)).or_default();
        s.0 += l.as_dvec3() * w;
        s.1 += g.irradiance.as_dvec3() * w;
    }
    acc.into_iter()
        .filter(|(_, (_, we))| we.min_element() > 0.0)
        .map(|(id, (wl, we))| {
            (
                id,
                (wl * std::f64::consts::PI / we).as_vec3().clamp(Rgb::ZERO, Rgb::ONE),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::irradiance::tests::{inward_sphere, observed};
    use super::super::irradiance::IrradianceOptions;
    use super::*;

    /// The fixed point on the sphere enclosure of the irradiance tests: object 1 (a lamp,
    /// radiance 1) and object 2 (albedo 0.6) are each observed on their `x < 0` half only;
    /// object 3 is never observed and truly has object 2's albedo, which is what the prior
    /// assumes. Then `M = a / (1 - 0.6 (b + c))` and every reflector shows `0.6 M`: the
    /// albedo of object 2 must come out at 0.6 (its observed elements are lit partly by
    /// filled light), the lamp's hidden half at 1 and object 3 at `0.6 M`.
    #[test]
    fn fixed_point_recovers_albedo_and_hidden_light() {
        let (_mesh, caster, el) = inward_sphere();
        let area = |id: u32| -> f64 {
            (0..el.len() as u32)
                .filter(|&e| el.object(e) == id)
                .map(|e| el.area(e) as f64)
                .sum()
        };
        let total = area(1) + area(2) + area(3);
        let (a, b, c) = (area(1) / total, area(2) / total, area(3) / total);
        let rho = 0.6;
        let m = a / (1.0 - rho * (b + c));
        let l = (rho * m) as f32;
        let centre_x = |e: u32| el.corners(e).iter().map(|p| p.x).sum::<f32>() / 3.0;
        let seen: Vec<(u32, Rgb)> = (0..el.len() as u32)
            .filter(|&e| el.object(e) != 3 && centre_x(e) < 0.0)
            .map(|e| (e, if el.object(e) == 1 { Rgb::ONE } else { Rgb::splat(l) }))
            .collect();
        let field = observed(&el, &seen);
        let mut op = IrradianceOperator::build(
            &caster,
            &field,
            IrradianceOptions {
                initial_samples: 256,
                ..Default::default()
            },
            0,
        );
        op.add_unobserved_elements(&caster, &field, 256);
        // Half of every hemisphere is observed: keep those elements in the albedo.
        let albedo_opts = AlbedoOptions {
            min_confidence: 0.3,
            ..Default::default()
        };
        let opts = UnobservedOptions {
            bounces: 10,
            ..Default::default()
        };
        let sol = solve_unobserved(&op, &field, None, &albedo_opts, &opts);
        let o2 = sol.albedo.objects[&2];
        let rho2 = o2.albedo.unwrap();
        println!("object 2 albedo {rho2:?} (truth {rho}), prior {:?}", sol.prior);
        assert!((rho2.x as f64 / rho - 1.0).abs() < 0.03, "{rho2:?}");
        assert!(o2.confidence < 0.7, "{o2:?}");
        assert!(sol.albedo.objects[&1].emitter_candidate);
        // Every point inside a sphere sees every part of it alike: no light can be told from
        // the albedos, and the never-observed object 3 is given none.
        assert!(!sol.light.accepted && sol.light.emitters.is_empty(), "{:?}", sol.light);
        assert!(sol.light.unexplained < 0.05, "{:?}", sol.light);
        assert_eq!(sol.fills[&1], Fill::Emit(Rgb::ONE));
        assert_eq!(sol.fills[&3], Fill::Reflect(sol.prior));
        // The prior is object 2's albedo of the previous iterate.
        assert!((sol.prior - rho2).abs().max_element() < 0.03, "{:?}", sol.prior);
        for e in 0..el.len() as u32 {
            if el.object(e) == 1 {
                assert_eq!(sol.radiance[e as usize], Some(Rgb::ONE));
            }
        }
        let mean = |id: u32| -> f64 {
            let (mut s, mut w) = (0.0, 0.0);
            for e in (0..el.len() as u32).filter(|&e| el.object(e) == id && !field.is_observed(e)) {
                s += sol.radiance[e as usize].unwrap().x as f64 * el.area(e) as f64;
                w += el.area(e) as f64;
            }
            s / w
        };
        let (m2, m3) = (mean(2), mean(3));
        println!(
            "hidden object 2 {m2:.4}, object 3 {m3:.4} (truth {l:.4}), {} iterations",
            sol.iterations
        );
        assert!(sol.iterations < opts.albedo_iterations, "converged early");
        assert!((m2 / l as f64 - 1.0).abs() < 0.03 && (m3 / l as f64 - 1.0).abs() < 0.03);
        // Without albedo iterations the hidden half keeps its object's mean: here the truth
        // too (the sphere is uniform), but object 3 reflects the default albedo instead.
        let first = solve_unobserved(
            &op,
            &field,
            None,
            &albedo_opts,
            &UnobservedOptions {
                albedo_iterations: 0,
                default_albedo: Rgb::splat(0.3),
                ..opts
            },
        );
        assert_eq!(first.fills[&3], Fill::Reflect(Rgb::splat(0.3)));
        assert_eq!(first.fills[&2], Fill::Constant(Rgb::splat(l)));
    }
}
