//! Minimum inter-phase spacing: the smallest 3D distance between two adjacent conductors'
//! centrelines at the same span station, over the clip and the stations both show.
//!
//! Both conductors are mapped into the same span frame, so equal `x` is the same station. In
//! its own plane a conductor is known in x and z; across the span only its plane's position is
//! known (the laser, a per-conductor range, or the stated assumption), so the distance is
//! `sqrt(Δy² + Δz²)` with `Δy` the planes' offset — out-of-plane galloping motion is not
//! observable by one camera and is not in it. The series are low-passed (fundamental plus a
//! few harmonics) first, as the minimum of a noisy distance is biased low by the noise.

use crate::series::Displacement;

/// The minimum found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MinSpacing {
    /// The distance, metres.
    pub spacing_m: f64,
    /// Sample index of the minimum.
    pub sample: usize,
    /// Station of the minimum, metres from the laser's aim point.
    pub x_m: f64,
    /// The static (rest) distance at that station, metres.
    pub static_m: f64,
}

/// The grid stations `i - 1, i` around `x` and the interpolation weight of `i`; `None`
/// outside the stations.
fn bracket(d: &Displacement, x: f64) -> Option<(usize, f64)> {
    let xs = &d.stations_x_m;
    if xs.len() < 2 || x < xs[0] || x > xs[xs.len() - 1] {
        return None;
    }
    let i = xs.partition_point(|&v| v < x).clamp(1, xs.len() - 1);
    Some((i, (x - xs[i - 1]) / (xs[i] - xs[i - 1])))
}

/// Whether the grid stations around `x` were on the mapped centreline on nearly every frame
/// ([`Displacement::on_line_throughout`]) and have no gap.
fn seen_always(d: &Displacement, x: f64) -> bool {
    bracket(d, x).is_some_and(|(i, _)| {
        d.on_line_throughout(i - 1)
            && d.on_line_throughout(i)
            && !d.gap[i - 1].iter().chain(&d.gap[i]).any(|g| *g)
    })
}

/// Height (static + smoothed motion) of a conductor at station `x` and sample `j`, by linear
/// interpolation between its grid stations; `None` outside its stations or in a gap.
fn height(d: &Displacement, smooth: &[Vec<f64>], x: f64, j: usize) -> Option<(f64, f64)> {
    let (i, w) = bracket(d, x)?;
    if d.gap[i - 1][j] || d.gap[i][j] {
        return None;
    }
    let lerp = |a: f64, b: f64| a + w * (b - a);
    let st = lerp(d.static_z_m[i - 1], d.static_z_m[i]);
    Some((st + lerp(smooth[i - 1][j], smooth[i][j]), st))
}

/// Static height of a conductor at station `x` above the camera, metres, by linear
/// interpolation; `None` outside its stations.
pub fn static_height(d: &Displacement, x: f64) -> Option<f64> {
    let (i, w) = bracket(d, x)?;
    Some(d.static_z_m[i - 1] + w * (d.static_z_m[i] - d.static_z_m[i - 1]))
}

/// The minimum over `stations` (a common grid of x) and all samples; `plane_offset_m` is the
/// horizontal distance between the two planes.
pub fn minimum(
    a: &Displacement,
    smooth_a: &[Vec<f64>],
    b: &Displacement,
    smooth_b: &[Vec<f64>],
    plane_offset_m: f64,
    stations: &[f64],
) -> Option<MinSpacing> {
    let n = a.grid.len.min(b.grid.len);
    let dy2 = plane_offset_m * plane_offset_m;
    let mut best: Option<MinSpacing> = None;
    // A station a conductor is not seen at on every frame is at the end of its view (a camera
    // turning carries it out, a line's visible end wanders across it) or behind something:
    // its series is bridged and held there, and the model fitted through that bends over the
    // cycles beside the gap (gimbal-drift: 5.85 m at the end station for 6.32 m at every
    // other). So is a station the line's visible end wanders across with the galloping: it
    // misses the same phase of every cycle, in bridges too short to be gaps, and the bridges
    // cut the peaks (huaian: 7.88 m at the end station for 7.99 m). The minimum is searched
    // on the stations both show throughout, when there are.
    let seen_throughout: Vec<f64> = stations
        .iter()
        .copied()
        .filter(|&x| seen_always(a, x) && seen_always(b, x))
        .collect();
    let stations = if seen_throughout.is_empty() {
        stations
    } else {
        &seen_throughout
    };
    for &x in stations {
        for j in 0..n {
            let (Some((za, sa)), Some((zb, sb))) =
                (height(a, smooth_a, x, j), height(b, smooth_b, x, j))
            else {
                continue;
            };
            let dist = (dy2 + (za - zb).powi(2)).sqrt();
            if best.is_none_or(|m| dist < m.spacing_m) {
                best = Some(MinSpacing {
                    spacing_m: dist,
                    sample: j,
                    x_m: x,
                    static_m: (dy2 + (sa - sb).powi(2)).sqrt(),
                });
            }
        }
    }
    best
}

/// The spacing at station `x` on every sample, from the same smoothed heights [`minimum`]
/// reads: the spacing-time curve through the minimum; `None` where either conductor is in a
/// gap or `x` is outside its stations.
pub fn at_station(
    a: &Displacement,
    smooth_a: &[Vec<f64>],
    b: &Displacement,
    smooth_b: &[Vec<f64>],
    plane_offset_m: f64,
    x: f64,
) -> Vec<Option<f64>> {
    let n = a.grid.len.min(b.grid.len);
    (0..n)
        .map(|j| {
            let (za, _) = height(a, smooth_a, x, j)?;
            let (zb, _) = height(b, smooth_b, x, j)?;
            Some((plane_offset_m.powi(2) + (za - zb).powi(2)).sqrt())
        })
        .collect()
}

/// The stations two conductors share: `n` equal steps over the overlap of their grids.
pub fn common_stations(a: &Displacement, b: &Displacement, n: usize) -> Option<Vec<f64>> {
    let lo = a.stations_x_m.first()?.max(*b.stations_x_m.first()?);
    let hi = a.stations_x_m.last()?.min(*b.stations_x_m.last()?);
    (hi > lo).then(|| crate::series::stations([lo, hi], n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::series::TimeGrid;

    fn curve(z0: f64, amp: f64, phase: f64, n: usize, fs: f64, xs: &[f64]) -> Displacement {
        Displacement {
            stations_x_m: xs.to_vec(),
            grid: TimeGrid {
                t0_s: 0.0,
                fs_hz: fs,
                len: n,
            },
            motion_m: xs
                .iter()
                .map(|x| {
                    (0..n)
                        .map(|j| {
                            amp * (1.0 - (x / 50.0).powi(2))
                                * (2.0 * std::f64::consts::PI * 0.4 * j as f64 / fs + phase).sin()
                        })
                        .collect()
                })
                .collect(),
            static_z_m: vec![z0; xs.len()],
            gap: vec![vec![false; n]; xs.len()],
            outside_share: vec![0.0; xs.len()],
        }
    }

    #[test]
    fn two_curves_of_known_minimum_distance() {
        // Upper phase 8 m above the lower, both +-1 m in antiphase at x = 0: the closest
        // approach is 8 - 2 = 6 m at x = 0 when the upper one is down (quarter period).
        let xs: Vec<f64> = (-20..=20).map(|k| k as f64).collect();
        let fs = 16.0;
        let a = curve(30.0, 1.0, std::f64::consts::PI, 500, fs, &xs);
        let b = curve(22.0, 1.0, 0.0, 500, fs, &xs);
        let st = common_stations(&a, &b, 41).unwrap();
        let m = minimum(&a, &a.motion_m, &b, &b.motion_m, 0.0, &st).unwrap();
        assert!((m.spacing_m - 6.0).abs() < 1e-6, "{m:?}");
        assert!(m.x_m.abs() < 1e-9);
        // sin(2π 0.4 t) = 1 for b (and -1 for a) at t = 0.625 s (+ k 2.5 s) = sample 10 + 40k.
        assert_eq!(m.sample % 40, 10, "{}", m.sample);
        assert!((m.static_m - 8.0).abs() < 1e-9);
        // Planes 5 m apart horizontally.
        let m5 = minimum(&a, &a.motion_m, &b, &b.motion_m, 5.0, &st).unwrap();
        assert!((m5.spacing_m - (25.0f64 + 36.0).sqrt()).abs() < 1e-6);
        // The curve through the minimum's station touches the minimum at its sample and
        // never goes below it.
        let curve = at_station(&a, &a.motion_m, &b, &b.motion_m, 0.0, m.x_m);
        assert_eq!(curve.len(), 500);
        assert!((curve[m.sample].unwrap() - m.spacing_m).abs() < 1e-12);
        assert!(curve.iter().all(|d| d.unwrap() >= m.spacing_m - 1e-12));
        assert!((curve[0].unwrap() - 8.0).abs() < 1e-9, "{:?}", curve[0]);
    }

    #[test]
    fn a_station_not_seen_throughout_is_left_out_of_the_minimum() {
        // The upper phase's end station (x = -20) leaves the view for the last 60 samples, and
        // the model bent through the hold there brings it 1.5 m down before the gap.
        let xs: Vec<f64> = (-20..=20).map(|k| k as f64).collect();
        let fs = 16.0;
        let mut a = curve(30.0, 1.0, std::f64::consts::PI, 500, fs, &xs);
        let b = curve(22.0, 1.0, 0.0, 500, fs, &xs);
        for j in 440..500 {
            a.gap[0][j] = true;
        }
        let mut smooth_a = a.motion_m.clone();
        for v in &mut smooth_a[0][400..440] {
            *v -= 1.5;
        }
        let st = common_stations(&a, &b, 41).unwrap();
        let m = minimum(&a, &smooth_a, &b, &b.motion_m, 0.0, &st).unwrap();
        assert!((m.spacing_m - 6.0).abs() < 1e-6, "{m:?}");
        assert!(m.x_m.abs() < 1e-9);
        // Where no station is seen throughout, every station is searched.
        for g in a.gap.iter_mut() {
            g[499] = true;
        }
        let m = minimum(&a, &smooth_a, &b, &b.motion_m, 0.0, &st).unwrap();
        assert!(m.spacing_m < 6.0 && m.x_m < -19.0, "{m:?}");
    }

    #[test]
    fn gaps_and_disjoint_stations() {
        let xs: Vec<f64> = (0..10).map(|k| k as f64).collect();
        let a = curve(10.0, 0.5, 0.0, 50, 10.0, &xs);
        let far: Vec<f64> = (20..30).map(|k| k as f64).collect();
        let b = curve(0.0, 0.5, 0.0, 50, 10.0, &far);
        assert!(common_stations(&a, &b, 10).is_none());
        let mut c = curve(0.0, 0.5, 0.0, 50, 10.0, &xs);
        c.gap
            .iter_mut()
            .for_each(|g| g.iter_mut().for_each(|v| *v = true));
        assert!(minimum(&a, &a.motion_m, &c, &c.motion_m, 0.0, &xs).is_none());
    }
}
