//! The minimum spacing of each pair of conductors, when and where, with its interval.

use super::conductor::Conductor;
use super::replicates::FLOOR_M;
use super::results::Report;
use crate::quantity::{Quantity, Reason};
use crate::result::*;
use crate::spacing;
use crate::uncertainty::FirstOrder;

impl Report<'_> {
    /// The spacing of pair `i`, conductors `a` and `b` . It reads the conductors' results for
    /// their pixel scales and amplitudes, and `pixel_jitter_px` when the noise model leaves
    /// the pixel noise to the residuals.
    pub(super) fn pair(
        &self,
        i: usize,
        [a, b]: [usize; 2],
        conductors: &[Conductor],
        results: &[ConductorResult],
        pixel_jitter_px: &[Option<f64>],
        warnings: &mut Vec<String>,
    ) -> PairResult {
        let spacing = self.spacing(i, [a, b], conductors, results, pixel_jitter_px, warnings);
        PairResult {
            a,
            b,
            // The caller knows the spatial order.
            adjacent: false,
            spacing,
            quality: crate::quality::Quality::new(&crate::quality::PAIR_VALUES),
        }
    }

    fn spacing(
        &self,
        i: usize,
        [a, b]: [usize; 2],
        conductors: &[Conductor],
        results: &[ConductorResult],
        pixel_jitter_px: &[Option<f64>],
        warnings: &mut Vec<String>,
    ) -> Quantity<Spacing> {
        let (geo, input, cfg, grid) = (self.geo, self.ctx.input, self.ctx.cfg, self.ctx.grid);
        let sigmas = self.sigmas;
        let (da, db) = match (&conductors[a].data, &conductors[b].data) {
            (Err(nm), _) | (_, Err(nm)) => {
                return Quantity::not(
                    nm.code,
                    format!(
                        "conductor {}: {}",
                        if conductors[a].data.is_err() { a } else { b },
                        nm.reason
                    ),
                )
            }
            (Ok(da), Ok(db)) => (da, db),
        };
        let off = geo.plane_offset_m(b) - geo.plane_offset_m(a);
        let Some(st) = spacing::common_stations(&da.disp, &db.disp, 2 * cfg.mc_stations.max(50))
        else {
            return Quantity::not(
                Reason::NoCommonStations,
                format!("conductors {a} and {b} share no span station seen in most frames"),
            );
        };
        let Some(m) = spacing::minimum(&da.disp, &da.smooth, &db.disp, &db.smooth, off, &st) else {
            return Quantity::not(
                Reason::MostlyLost,
                format!("conductors {a} and {b} are never both tracked at a shared station"),
            );
        };
        let scale = pixel_scale_for_pair(results, a, b);
        let sigma_px = cfg
            .noise
            .pixel_sigma_px
            .or_else(|| {
                pixel_jitter_px[a]
                    .zip(pixel_jitter_px[b])
                    .map(|(x, y)| x.max(y))
            })
            .unwrap_or(0.0);
        let first_order = FirstOrder::new(
            self.runs.d_range(&|r| r.spacing[i]),
            self.runs.d_pitch(&|r| r.spacing[i]),
            std::f64::consts::SQRT_2 * scale,
            sigmas.range_m,
            sigmas.pitch_deg,
            sigma_px,
        );
        let (ci, mc) = match self.runs.interval(
            m.spacing_m,
            self.runs.reference.spacing[i],
            &|r| r.spacing[i],
            FLOOR_M,
            first_order.total,
        ) {
            Err(why) => return Quantity::not(Reason::MostlyLost, why),
            Ok(v) => v,
        };
        // The across-span motion of galloping orbits moves along the camera's rays and is not
        // observed, so it is not in the minimum, and it errs the minimum two ways. It changes
        // the distance between side-by-side planes: bounded for orbits of any phase by the
        // noise model's axis ratio on each conductor's measured vertical amplitude, projected
        // on the direction between the two (|Δy| / spacing). And a conductor pushed towards
        // the camera by δy is read in its plane higher by z/D δy (z its height above the
        // camera, D its plane's distance). For orbits alike (one axis ratio and sense) the
        // pair's difference in δy is nil when their vertical distance is extreme, where the
        // minimum is read, and what is left is the common δy times the difference in z/D:
        // stacked phases 9.3 m apart at 97 m read 0.02 m close for orbits of ratio 0.1.
        let ratio = cfg.noise.unobserved_orbit_axis_ratio;
        let half = |c: usize| {
            results[c]
                .amplitude
                .value()
                .map_or(0.0, |x| 0.5 * x.amplitude_m)
        };
        let side = if off.abs() > 1e-6 {
            ratio * (half(a) + half(b)) * (off.abs() / m.spacing_m.max(off.abs()))
        } else {
            0.0
        };
        let slope = |c: usize, d: &crate::series::Displacement| {
            let plane_m = geo.report().planes.get(c).map(|p| p.distance_m);
            spacing::static_height(d, m.x_m)
                .zip(plane_m)
                .map_or(0.0, |(z, dist)| z / dist.max(1e-9))
        };
        let leak =
            ratio * (slope(a, &da.disp) - slope(b, &db.disp)).abs() * 0.5 * (half(a) + half(b));
        if side > 0.0 {
            warnings.push(format!(
                "spacing {a}-{b}: the phases lie side by side ({:.2} m between their planes, {}); their across-span motion is not seen by one camera, so the interval allows ±{:.2} m for it (orbits up to axis ratio {ratio}, noise.unobserved_orbit_axis_ratio)",
                off.abs(),
                geo.report().planes[b].basis,
                side + leak
            ));
        }
        let unobserved_m = side + leak;
        let ci = [ci[0] - unobserved_m, ci[1] + unobserved_m];
        let first = conductors[a].mapped.iter().position(|m| m.is_some());
        let px = first.and_then(|f| {
            input.centrelines[a][f]
                .as_ref()
                .and_then(|p| geo.pixel_at_station(a, f, p, m.x_m))
        });
        let rep = geo.report();
        let curve = spacing::at_station(&da.disp, &da.smooth, &db.disp, &db.smooth, off, m.x_m);
        let series = SpacingSeries {
            station_x_m: m.x_m,
            t_s: (0..curve.len()).map(|j| grid.t(j)).collect(),
            spacing_m: curve,
        };
        Quantity::Measured(Spacing {
            min_spacing_m: m.spacing_m,
            ci95_m: [ci[0].max(0.0), ci[1]],
            time_s: grid.t(m.sample),
            station: Station {
                x_m: m.x_m,
                pixel_first_frame: px,
            },
            static_spacing_m: m.static_m,
            plane_offset_m: off,
            basis: format!(
                "conductor {a}: {}; conductor {b}: {}",
                rep.planes[a].basis, rep.planes[b].basis
            ),
            first_order,
            monte_carlo: mc,
            unobserved_motion_m: unobserved_m,
            series,
        })
    }
}

/// Metres per pixel of the pair's first conductor at its amplitude station (for the
/// first-order pixel term of a spacing), from its first-order budget.
fn pixel_scale_for_pair(results: &[ConductorResult], a: usize, b: usize) -> f64 {
    let scale = |c: usize| {
        results[c].amplitude.value().and_then(|amp| {
            let f = amp.first_order;
            (f.sigma_pixel_px > 0.0).then(|| f.pixel / f.sigma_pixel_px)
        })
    };
    scale(a).or(scale(b)).unwrap_or(0.0)
}
