//! A snapshot's arithmetic: from the solved radiosity fixed point, the albedo report and the
//! BRDF fits to what is published per object ([`ObjectEstimate`]) and per mesh vertex.
//!
//! **Emitters** of a snapshot are the objects the albedo report flags
//! ([`crate::estimate::albedo`], "Emitters"); they are not sticky: a later snapshot may
//! clear what an early one flagged, or flag what an early one could not yet tell from a
//! surface lit by something unseen.
//!
//! **Lobe-corrected albedo**: for an object with a fitted lobe, the albedo with the lobe
//! taken out of each observation ([`ObjectBrdfFit::diffuse_albedo`]); the robust diffuse
//! radiance still holds the part of the lobe every view sees, which is what the uncorrected
//! (`apparent_albedo`) keeps.
//!
//! **Per-vertex albedo** (for `albedo.ply`): for each triangle and each of its corners, the
//! element of the triangle touching that corner contributes its albedo weighted by its area
//! (a glossy object's elements scaled by its lobe-corrected over its apparent albedo); a
//! vertex's albedo is the weighted mean over its triangles. Vertices with no estimated
//! element around them take their object's albedo; emitters' vertices are 0 (emitters have
//! no albedo). The per-vertex confidence is the same weighted mean of the elements' albedo
//! confidence (0 where no element around the vertex was estimated, and on emitters).

use std::collections::{BTreeMap, BTreeSet};

use glam::DVec3;

use crate::estimate::brdf_fit::{BrdfFit, ObjectBrdfFit};
use crate::estimate::LightBalance;
use crate::estimate::{AlbedoReport, ElementIrradiance, ObjectRadiance, SurfaceElements};
use crate::mesh::Mesh;
use crate::snapshot::{ClippedLight, InferredLight, LightReport, MaterialUncertainty, ObjectEstimate};
use crate::Rgb;

/// The objects a snapshot reports as emitters: those the albedo report flags.
pub fn emitters(report: &AlbedoReport) -> BTreeSet<u32> {
    report
        .objects
        .iter()
        .filter(|(_, o)| o.emitter)
        .map(|(id, _)| *id)
        .collect()
}

/// Per object with a fitted lobe (`results[i]` the fit of `fits[i]`, not diffuse-only), its
/// lobe-corrected albedo; `radiance` is the incident radiance per element, `irradiance` the
/// solved irradiance per element.
pub fn lobe_corrected_albedo(
    fits: &[(u32, ObjectBrdfFit)],
    results: &[Option<BrdfFit>],
    radiance: &[Rgb],
    irradiance: &[Option<ElementIrradiance>],
) -> BTreeMap<u32, Rgb> {
    fits.iter()
        .zip(results)
        .filter_map(|((id, fitter), fit)| {
            let f = fit.as_ref().filter(|f| !f.diffuse_only)?;
            let a = fitter.diffuse_albedo(f, &|e| radiance[e as usize], &|e| {
                irradiance
                    .get(e as usize)
                    .and_then(|x| x.as_ref())
                    .map(|x| x.irradiance)
            })?;
            Some((*id, a))
        })
        .collect()
}

/// What [`object_estimates`] reads per object besides the fits.
pub struct SnapshotInputs<'a> {
    /// The albedo report of the snapshot's fixed point.
    pub report: &'a AlbedoReport,
    /// The radiance field's per-object summary ([`crate::estimate::RadianceField::objects`]: area, observed
    /// area, mean radiance, clipped pixels).
    pub radiance: &'a BTreeMap<u32, ObjectRadiance>,
    /// The snapshot's emitters ([`emitters`]).
    pub emitters: &'a BTreeSet<u32>,
    /// Lobe-corrected albedo of glossy objects ([`lobe_corrected_albedo`]).
    pub corrected: &'a BTreeMap<u32, Rgb>,
    /// Pixel observations integrated per object.
    pub observations: &'a BTreeMap<u32, u64>,
    /// Object names by id, when the caller gave them.
    pub names: Option<&'a BTreeMap<u32, String>>,
    /// Per object, the share of its irradiance from light no frame saw
    /// ([`LightBalance::object_shares`]).
    pub light_shares: &'a BTreeMap<u32, f32>,
    /// The emitters whose pixels clipped, as solved ([`crate::estimate::solve_clipped_emission`]).
    pub clipped: &'a LightBalance,
}

/// The largest relative sigma of the clipped emitters' emission (1 for an unconstrained one,
/// 0 when nothing clipped).
fn clipped_rel_sigma(clipped: &LightBalance) -> f32 {
    clipped
        .emitters
        .iter()
        .map(|x| {
            if clipped.unconstrained.contains(&x.object) {
                1.0
            } else {
                crate::snapshot::max_relative_sigma(x.sigma.to_array(), x.emission.to_array()).min(1.0)
            }
        })
        .fold(0.0f32, f32::max)
}

/// The published estimate of every object with a BRDF fit (`results[i]` the fit of
/// `fits[i]`), by ascending id as `fits` is ordered.
pub fn object_estimates(
    fits: &[(u32, ObjectBrdfFit)],
    results: &[Option<BrdfFit>],
    inp: &SnapshotInputs,
) -> Vec<ObjectEstimate> {
    let objects = inp.radiance;
    let rel_sigma = clipped_rel_sigma(inp.clipped);
    fits.iter()
        .zip(results)
        .map(|((id, fitter), fit)| {
            let alb = inp.report.objects.get(id);
            let rad = objects.get(id);
            let emitter = inp.emitters.contains(id);
            let diffuse = emitter || fit.as_ref().is_none_or(|f| f.diffuse_only);
            let apparent = if emitter {
                None
            } else {
                alb.and_then(|a| a.albedo).map(|a| a.to_array())
            };
            let albedo = match inp.corrected.get(id) {
                Some(c) if !emitter => Some(c.to_array()),
                _ => apparent,
            };
            ObjectEstimate {
                id: *id,
                name: inp.names.and_then(|n| n.get(id).cloned()),
                albedo,
                apparent_albedo: apparent,
                roughness: if diffuse {
                    1.0
                } else {
                    fit.as_ref().map_or(1.0, |f| f.roughness)
                },
                specular: if diffuse {
                    0.0
                } else {
                    fit.as_ref().map_or(0.0, |f| f.specular)
                },
                diffuse_only: diffuse,
                emitter,
                emission: if emitter {
                    match inp.clipped.emitters.iter().find(|x| x.object == *id) {
                        Some(x) => Some(x.emission.to_array()),
                        None => rad.and_then(|r| r.mean).map(|m| m.to_array()),
                    }
                } else {
                    None
                },
                observations: inp.observations.get(id).copied().unwrap_or(0),
                uncertainty: MaterialUncertainty {
                    albedo_confidence: alb.map_or(0.0, |a| a.confidence),
                    roughness_sigma: fit.as_ref().map(|f| f.roughness_sigma),
                    specular_sigma: fit.as_ref().map(|f| f.specular_sigma),
                    roughness_range: fit.as_ref().filter(|_| !diffuse).map(|f| f.roughness_range),
                    brdf_observations: fitter.kept(),
                    observed_fraction: rad.map_or(0.0, |r| {
                        if r.area > 0.0 {
                            (r.observed_area / r.area) as f32
                        } else {
                            0.0
                        }
                    }),
                    unexplained_light: inp.light_shares.get(id).copied().unwrap_or(0.0),
                    clipped_light: inp.clipped.object_shares.get(id).copied().unwrap_or(0.0),
                    clipped_light_sigma: inp.clipped.object_shares.get(id).copied().unwrap_or(0.0) * rel_sigma,
                },
            }
        })
        .collect()
}

/// The published light report of a snapshot from its fixed point's light balance
/// ([`crate::estimate::inferred`]) and the ceilings given the ceiling prior.
pub fn light_report(
    light: &LightBalance,
    assumed_ceilings: &[u32],
    clipped: &LightBalance,
    objects: &BTreeMap<u32, ObjectRadiance>,
    names: Option<&BTreeMap<u32, String>>,
) -> LightReport {
    LightReport {
        clipped: clipped
            .emitters
            .iter()
            .map(|x| {
                let o = objects.get(&x.object);
                ClippedLight {
                    id: x.object,
                    name: names.and_then(|n| n.get(&x.object).cloned()),
                    clipped_share: o.map_or(0.0, |o| o.clipped_share()),
                    floor: o.and_then(|o| o.clipped_mean).unwrap_or(Rgb::ZERO).to_array(),
                    emission: x.emission.to_array(),
                    emission_sigma: x.sigma.to_array(),
                    constrained: !clipped.unconstrained.contains(&x.object),
                    area_m2: x.area,
                }
            })
            .collect(),
        unexplained: light.unexplained,
        accepted: light.accepted,
        inferred: light
            .emitters
            .iter()
            .map(|x| InferredLight {
                id: x.object,
                name: names.and_then(|n| n.get(&x.object).cloned()),
                emission: x.emission.to_array(),
                emission_sigma: x.sigma.to_array(),
                area_m2: x.area,
                power: x.power().to_array(),
            })
            .collect(),
        gain: light.gain,
        f_statistic: light.f_statistic,
        cells: light.cells,
        objects: light.objects,
        regions: light.regions,
        assumed_ceilings: assumed_ceilings.to_vec(),
    }
}

/// Per-vertex albedo and confidence of `mesh` (module docs), from the elements' albedo of
/// `report`, the published `objects` (fallback per object) and the lobe-corrected albedo.
pub fn vertex_albedo(
    mesh: &Mesh,
    elements: &SurfaceElements,
    report: &AlbedoReport,
    objects: &[ObjectEstimate],
    corrected: &BTreeMap<u32, Rgb>,
    emitters: &BTreeSet<u32>,
) -> (Vec<Rgb>, Vec<f32>) {
    let object_albedo: BTreeMap<u32, Rgb> = objects
        .iter()
        .filter_map(|o| o.albedo.map(|a| (o.id, Rgb::from_array(a))))
        .collect();
    // Elements of glossy objects are scaled by the object's lobe-corrected / raw albedo.
    let scale: BTreeMap<u32, Rgb> = corrected
        .iter()
        .filter_map(|(id, c)| {
            let raw = report.objects.get(id)?.albedo?;
            (raw.min_element() > 0.0).then(|| (*id, *c / raw))
        })
        .collect();
    let nv = mesh.positions.len();
    let mut sum = vec![DVec3::ZERO; nv];
    let mut conf = vec![0.0f64; nv];
    let mut w = vec![0.0f64; nv];
    let corner_bary = [(1e-4, 1e-4), (1.0 - 2e-4, 1e-4), (1e-4, 1.0 - 2e-4)];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if emitters.contains(&mesh.face_object[t]) {
            continue;
        }
        for (c, &v) in tri.iter().enumerate() {
            let (b1, b2) = corner_bary[c];
            let e = elements.element_of(t as u32, b1, b2);
            if let Some(a) = &report.elements[e as usize] {
                let area = elements.area(e) as f64;
                let s = scale.get(&mesh.face_object[t]).copied().unwrap_or(Rgb::ONE);
                sum[v as usize] += (a.albedo * s).min(Rgb::ONE).as_dvec3() * area;
                conf[v as usize] += a.confidence as f64 * area;
                w[v as usize] += area;
            }
        }
    }
    let mut fallback = vec![Rgb::ZERO; nv];
    for (t, tri) in mesh.triangles.iter().enumerate() {
        if let Some(a) = object_albedo.get(&mesh.face_object[t]) {
            for &v in tri {
                fallback[v as usize] = *a;
            }
        }
    }
    let albedo = (0..nv)
        .map(|v| {
            if w[v] > 0.0 {
                (sum[v] / w[v]).as_vec3()
            } else {
                fallback[v]
            }
        })
        .collect();
    let confidence = (0..nv)
        .map(|v| if w[v] > 0.0 { (conf[v] / w[v]) as f32 } else { 0.0 })
        .collect();
    (albedo, confidence)
}
