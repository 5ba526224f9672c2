//! The radiosity step (module docs of [`super`], "Unobserved hits"): rays of their own for
//! the elements no frame has observed, and the gather that fills them, solving those of
//! reflecting objects for `L = rho / pi E` by Jacobi sweeps.

use rayon::prelude::*;

use super::gather::{Gradient, Source};
#[cfg(doc)]
use super::ElementIrradiance;
use super::{Fill, FilledGather, IrradianceOperator};
use crate::estimate::radiance::RadianceField;
use crate::raycast::RayCaster;
use crate::Rgb;

impl IrradianceOperator {
    /// Casts rays for every element `field` has not observed that has fewer than `samples`
    /// (topping it up to `samples`), whether its object is partly observed or never observed:
    /// what [`Self::gather_filled`] needs to solve for their light. Returns the rays cast.
    pub fn add_unobserved_elements(&mut self, caster: &RayCaster, field: &RadianceField, samples: u32) -> u64 {
        self.add_unobserved_elements_within(caster, field, samples, u64::MAX)
    }

    /// Like [`Self::add_unobserved_elements`], within a budget: elements in index order
    /// while their rays fit in `max_rays`. Returns the rays cast.
    pub fn add_unobserved_elements_within(
        &mut self,
        caster: &RayCaster,
        field: &RadianceField,
        samples: u32,
        max_rays: u64,
    ) -> u64 {
        let mut budget = max_rays;
        let mut plan: Vec<(u32, u32)> = Vec::new();
        if samples != self.unobserved_samples {
            self.unobserved_done = 0;
            self.unobserved_samples = samples;
        }
        let mut e = self.unobserved_done;
        while e < self.elements.len() as u32 {
            let have = self.hits[e as usize].len() as u32;
            if !field.is_observed(e) && have < samples {
                let need = (samples - have) as u64;
                if budget < need {
                    break;
                }
                budget -= need;
                plan.push((e, samples - have));
            }
            e += 1;
        }
        // Every element below `e` is now observed or has `samples` (those of `plan` once cast).
        self.unobserved_done = e;
        self.cast(caster, &plan)
    }

    /// Like [`Self::gather`], but the unobserved elements are filled by `fill(object id)`
    /// (module docs, "Unobserved hits"): [`Fill::Reflect`] elements are solved for as diffuse
    /// reflectors, `L = rho / pi E` with `E` gathered from their own cached rays, by
    /// `bounces` Jacobi sweeps (each sweep lets light bounce once more between unobserved
    /// surfaces). A sweep starts from the object's mean observed radiance, or from zero when
    /// the object was never observed. Elements of a `Reflect` object without rays keep the
    /// object's mean observed radiance (or are unknown). Everything filled counts in
    /// [`ElementIrradiance::filled_fraction`], so the confidence of the elements it lights
    /// drops accordingly. With `fit_gradient`, the final gather also fits `E`'s gradient
    /// along each element (module docs, "Light that changes along an element").
    pub fn gather_filled(
        &self,
        field: &RadianceField,
        fill: &dyn Fn(u32) -> Fill,
        bounces: u32,
        fit_gradient: bool,
    ) -> FilledGather {
        let el = &*self.elements;
        let objects = field.objects();
        let object_mean = |e: u32| objects.get(&el.object(e)).and_then(|o| o.mean);
        // Per reflector: element, `rho / pi`, emission, and whether its object was never
        // observed (its solved radiance is then a guess, `Source::Guessed`).
        let mut reflect: Vec<(usize, Rgb, Rgb, bool)> = Vec::new();
        let filled = |m: Rgb, guessed: bool| if guessed { Source::Guessed(m) } else { Source::Filled(m) };
        let mut sources: Vec<Source> = (0..el.len() as u32)
            .map(|e| {
                if let Fill::Clipped(l) = fill(el.object(e)) {
                    return Source::Observed(l.max(Rgb::ZERO));
                }
                if let Some(m) = field.mean(e) {
                    return Source::Observed(m);
                }
                let mean = object_mean(e);
                let guessed = mean.is_none();
                let start = match mean {
                    Some(m) => Source::Filled(m),
                    None => Source::Unknown,
                };
                let with_emission = |s: Source, le: Rgb| match s {
                    Source::Filled(m) => Source::Filled(m + le),
                    _ => filled(le, guessed),
                };
                match fill(el.object(e)) {
                    Fill::Reflect(rho) if !self.hits[e as usize].is_empty() => {
                        let rho = rho.clamp(Rgb::ZERO, Rgb::ONE);
                        reflect.push((e as usize, rho / std::f32::consts::PI, Rgb::ZERO, guessed));
                        start
                    }
                    Fill::Reflect(_) => start,
                    Fill::Inferred { albedo, emission } => {
                        let le = emission.max(Rgb::ZERO);
                        if !self.hits[e as usize].is_empty() {
                            let rho = albedo.clamp(Rgb::ZERO, Rgb::ONE);
                            reflect.push((e as usize, rho / std::f32::consts::PI, le, guessed));
                        }
                        with_emission(start, le)
                    }
                    Fill::Constant(l) => filled(l.max(Rgb::ZERO), guessed),
                    Fill::Emit(l) => Source::Emitted(l.max(Rgb::ZERO)),
                    Fill::Clipped(l) => Source::Observed(l.max(Rgb::ZERO)),
                    Fill::Unknown => Source::Unknown,
                }
            })
            .collect();
        for _ in 0..bounces {
            let next: Vec<Rgb> = reflect
                .par_iter()
                .map(|&(e, k, le, _)| k * self.gather_one(e, &sources, Gradient::Skip).irradiance + le)
                .collect();
            for (&(e, _, _, guessed), l) in reflect.iter().zip(next) {
                sources[e] = filled(l, guessed);
            }
        }
        let radiance = sources
            .iter()
            .map(|s| match s {
                Source::Observed(m) | Source::Filled(m) | Source::Emitted(m) | Source::Guessed(m) => Some(*m),
                Source::Unknown => None,
            })
            .collect();
        FilledGather {
            irradiance: self.gather_sources(&sources, if fit_gradient { Gradient::Fit } else { Gradient::Skip }),
            radiance,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{area_mean, inward_sphere, observed};
    use super::super::IrradianceOptions;
    use super::*;

    /// The radiosity fill against the sphere's analytic answer. Object 1 is a lamp observed
    /// at radiance 1; object 2 (albedo 0.6) is observed where `x < 0` at its true radiance
    /// and hidden where `x >= 0`; object 3 (albedo 0.4) is never observed. With area
    /// fractions `a, b, c`, the mean radiance is `M = a + b L_2 + c L_3` and `L_i = rho_i M`,
    /// so `M = a / (1 - 0.6 b - 0.4 c)`: the hidden half of object 2 must come out like its
    /// observed (symmetric) half, and object 3 at `0.4 M`.
    #[test]
    fn radiosity_fill_matches_the_sphere_enclosure() {
        let (_mesh, caster, el) = inward_sphere();
        let total: f64 = (0..el.len() as u32).map(|e| el.area(e) as f64).sum();
        let frac = |id: u32| area_mean(&el, |_| true, |e| (el.object(e) == id) as u64 as f64);
        let (a, b, c) = (frac(1), frac(2), frac(3));
        assert!(
            a > 0.15 && b > 0.3 && c > 0.2 && (a + b + c - 1.0).abs() < 1e-9,
            "{a} {b} {c} of {total}"
        );
        let (rho2, rho3) = (0.6f32, 0.4f32);
        let m = a / (1.0 - rho2 as f64 * b - rho3 as f64 * c);
        let (l2, l3) = (rho2 as f64 * m, rho3 as f64 * m);
        let centre_x = |e: u32| el.corners(e).iter().map(|p| p.x).sum::<f32>() / 3.0;
        let hidden = |e: u32| el.object(e) == 3 || (el.object(e) == 2 && centre_x(e) >= 0.0);
        let seen: Vec<(u32, Rgb)> = (0..el.len() as u32)
            .filter(|&e| !hidden(e))
            .map(|e| {
                (
                    e,
                    if el.object(e) == 1 {
                        Rgb::ONE
                    } else {
                        Rgb::splat(l2 as f32)
                    },
                )
            })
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
        let cast = op.add_unobserved_elements(&caster, &field, 256);
        assert_eq!(cast, 256 * (el.len() - seen.len()) as u64);
        assert_eq!(op.add_unobserved_elements(&caster, &field, 256), 0);
        let fill = |id: u32| match id {
            2 => Fill::Reflect(Rgb::splat(rho2)),
            3 => Fill::Reflect(Rgb::splat(rho3)),
            _ => Fill::Unknown,
        };
        let solved = op.gather_filled(&field, &fill, 20, false);
        let lum = |e: u32| solved.radiance[e as usize].unwrap().x as f64;
        let hidden2 = |e: u32| el.object(e) == 2 && hidden(e);
        let mean2 = area_mean(&el, hidden2, lum);
        let mean3 = area_mean(&el, |e| el.object(e) == 3, lum);
        println!("hidden half {mean2:.4} (truth {l2:.4}), never observed {mean3:.4} (truth {l3:.4})");
        assert!((mean2 / l2 - 1.0).abs() < 0.03, "{mean2} vs {l2}");
        assert!((mean3 / l3 - 1.0).abs() < 0.03, "{mean3} vs {l3}");
        // Per element: 256 samples, about 6 % relative error each.
        for e in (0..el.len() as u32).filter(|&e| hidden(e)) {
            let t = if el.object(e) == 2 { l2 } else { l3 };
            assert!((lum(e) / t - 1.0).abs() < 0.3, "element {e}: {} vs {t}", lum(e));
        }
        // Observed elements keep their observations; grey stays grey.
        assert!(seen.iter().all(|&(e, l)| solved.radiance[e as usize] == Some(l)));
        let r = solved.radiance[seen[0].0 as usize].unwrap();
        assert!(r.x == r.y && r.y == r.z);
        // Filled light is not observed light: the lamp's confidence is the observed share of
        // the sphere, and the rest is filled.
        let lamp = |e: u32| el.object(e) == 1;
        let g = |e: u32| solved.irradiance[e as usize].unwrap();
        let obs = area_mean(&el, lamp, |e| g(e).observed_fraction as f64);
        let filled = area_mean(&el, lamp, |e| g(e).filled_fraction as f64);
        let hidden_share = area_mean(&el, |_| true, |e| hidden(e) as u64 as f64);
        assert!((filled - hidden_share).abs() < 0.03, "{filled} vs {hidden_share}");
        assert!((obs - (1.0 - hidden_share)).abs() < 0.03, "{obs}");
        // Plain gathering fills the hidden half with its object's mean and leaves object 3
        // dark and unknown.
        let plain = op.gather(&field);
        let unknown = area_mean(&el, lamp, |e| plain[e as usize].unwrap().unknown_fraction as f64);
        assert!((unknown - c).abs() < 0.03, "{unknown} vs {c}");
        // One sweep is one bounce: object 3 then misses the light it sends itself (a
        // relative `rho_3 c`, about 10 %).
        let once = op.gather_filled(&field, &fill, 1, false);
        let once3 = area_mean(
            &el,
            |e| el.object(e) == 3,
            |e| once.radiance[e as usize].unwrap().x as f64,
        );
        assert!(once3 < 0.95 * l3, "{once3} vs {l3}");
        // A constant fill is taken as given, without sweeps.
        let constant = op.gather_filled(
            &field,
            &|id| {
                if id == 3 {
                    Fill::Constant(Rgb::splat(2.0))
                } else {
                    fill(id)
                }
            },
            5,
            false,
        );
        assert!((0..el.len() as u32)
            .filter(|&e| el.object(e) == 3)
            .all(|e| constant.radiance[e as usize] == Some(Rgb::splat(2.0))));
    }
}
