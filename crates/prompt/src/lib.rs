//! Stage 1: the operator's taps on frame 0 become conductor prompts (paper §3.3).
//!
//! A finger on a tablet lands within a few to twenty pixels of a conductor that is itself one
//! or two pixels wide. Each tap is moved onto its conductor's centre line by line-centre
//! adsorption ([`adsorb`], the operation itself, lives with the other thin-line primitives in
//! [`gallop_imgproc::adsorb`], since the line tracker re-adsorbs with it too): foreground in a
//! circle of radius R = 40 px, the nearest crest pixel (P_init), the tangent by PCA, and the
//! sub-pixel midpoint of the cross-section along the normal (P_center). A tap on one
//! sub-conductor of a bundle (500 kV lines) is moved to the bundle's centre.
//!
//! [`adsorb_all`] does this for every tap of a session and checks the taps together: each must
//! lie in the image and find a conductor, and no two may land on one conductor
//! ([`same_conductor`], which follows the line from one adsorbed point to the other). A tap
//! with no conductor within R is an error naming the nearest line-like structure, if any, and
//! how far it is. The core (`gallop-pipeline`) turns each adsorbed tap and the session's
//! negative taps into the point prompts its conductor's `Segmenter` starts from.

pub use gallop_imgproc::adsorb::{adsorb, AdsorbConfig, AdsorbError, Adsorbed};

use gallop_imgproc::adsorb::check_inside;
use gallop_imgproc::trace::{Follower, LineLook, TraceConfig};
use gallop_imgproc::LumaImage;

/// Why the taps of a session were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PromptError {
    /// One tap could not be adsorbed (outside the image, no conductor near, bad settings).
    #[error(transparent)]
    Tap(#[from] AdsorbError),
    /// Two taps landed on one conductor.
    #[error(
        "taps {first} and {second} are on the same conductor (centres ({:.1}, {:.1}) and \
         ({:.1}, {:.1})); tap each conductor once", a[0], a[1], b[0], b[1]
    )]
    SameConductor {
        /// The earlier tap.
        first: usize,
        /// The later tap.
        second: usize,
        /// Centre of the earlier tap.
        a: [f64; 2],
        /// Centre of the later tap.
        b: [f64; 2],
    },
}

/// Adsorbs every tap of a session (click order) and checks them together: each must lie in
/// the image and find a conductor, and no two may land on the same conductor.
pub fn adsorb_all(
    luma: &LumaImage,
    taps_px: &[[f64; 2]],
    negatives: &[[f64; 2]],
    cfg: &AdsorbConfig,
) -> Result<Vec<Adsorbed>, PromptError> {
    for (i, &t) in taps_px.iter().enumerate() {
        check_inside(luma, i, t)?;
    }
    // Each tap's search is independent and costs tens of milliseconds (the ridge measure over
    // its disc at every width, slope and polarity): on the pool, so a terminal's tap preview
    // with several conductors answers within a tap's budget. The first refused tap in click
    // order is the one reported, as in a sequential pass.
    use rayon::prelude::*;
    let found: Vec<Result<Adsorbed, _>> = taps_px
        .par_iter()
        .enumerate()
        .map(|(i, &t)| adsorb(luma, i, t, negatives, cfg))
        .collect();
    let out = found.into_iter().collect::<Result<Vec<Adsorbed>, _>>()?;
    for j in 1..out.len() {
        for i in 0..j {
            if same_conductor(luma, &out[i], &out[j]) {
                return Err(PromptError::SameConductor {
                    first: i,
                    second: j,
                    a: out[i].centre_px,
                    b: out[j].centre_px,
                });
            }
        }
    }
    Ok(out)
}

/// Whether two adsorbed taps lie on the same conductor: nearly the same point and direction,
/// or the line followed from one reaches the other's column within a few pixels of it with a
/// similar direction.
pub fn same_conductor(luma: &LumaImage, a: &Adsorbed, b: &Adsorbed) -> bool {
    let angle = |x: &Adsorbed, y: &Adsorbed| {
        (x.tangent[0] * y.tangent[1] - x.tangent[1] * y.tangent[0])
            .abs()
            .asin()
            .to_degrees()
    };
    let d = (a.centre_px[0] - b.centre_px[0]).hypot(a.centre_px[1] - b.centre_px[1]);
    let tol = 3.0f64.max(a.width_px.max(b.width_px));
    if d <= tol {
        // Two conductors crossing meet at a point too; only a similar direction makes them one.
        return angle(a, b) < 10.0;
    }
    let cfg = TraceConfig::default();
    let reaches = |x: &Adsorbed, y: &Adsorbed| -> bool {
        if x.tangent[0] < 0.3 {
            // A steep line: the column follower does not apply; fall back to the straight
            // line through x along its tangent.
            let (du, dv) = (
                y.centre_px[0] - x.centre_px[0],
                y.centre_px[1] - x.centre_px[1],
            );
            let off = (du * -x.tangent[1] + dv * x.tangent[0]).abs();
            return off <= tol && angle(x, y) < 10.0;
        }
        let Some(look): Option<LineLook> =
            gallop_imgproc::adsorb::look_of(luma, x, x.centre_px, &cfg)
        else {
            return false;
        };
        let dir = if y.centre_px[0] >= x.centre_px[0] {
            1
        } else {
            -1
        };
        let target = y.centre_px[0].round() as i64;
        let follower = Follower {
            luma,
            look: &look,
            exclude: &[],
            cfg: &cfg,
        };
        let pts = follower.follow(x.centre_px, x.slope(), dir, Some(target));
        match pts.last() {
            Some(p) if (p[0] - target as f64).abs() < 0.5 => {
                (p[1] - y.centre_px[1]).abs() <= tol && angle(x, y) < 15.0
            }
            _ => false,
        }
    };
    reaches(a, b) || reaches(b, a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_imgproc::synth::{draw_scene, Line};

    fn cfg() -> AdsorbConfig {
        AdsorbConfig::default()
    }

    #[test]
    fn session_checks_outside_and_duplicate_taps() {
        let c1 = Line::straight(0.02, 60.0, 1.0);
        let c2 = Line::straight(-0.02, 140.0, 1.0);
        let img = draw_scene(400, 200, &[c1, c2], 0.01, 0.7, 11);
        let ok = adsorb_all(&img, &[[100.0, 65.0], [300.0, 130.0]], &[], &cfg()).unwrap();
        assert_eq!(ok.len(), 2);
        let out = adsorb_all(&img, &[[100.0, 65.0], [400.0, 10.0]], &[], &cfg()).unwrap_err();
        assert!(
            matches!(
                out,
                PromptError::Tap(AdsorbError::OutsideImage { tap: 1, .. })
            ),
            "{out}"
        );
        assert!(out.to_string().contains("outside the 400x200 image"));
        let nan = adsorb_all(&img, &[[f64::NAN, 65.0]], &[], &cfg()).unwrap_err();
        assert!(matches!(
            nan,
            PromptError::Tap(AdsorbError::NotFinite { tap: 0, .. })
        ));
        let dup = adsorb_all(&img, &[[50.0, 63.0], [350.0, 70.0]], &[], &cfg()).unwrap_err();
        assert!(
            matches!(
                dup,
                PromptError::SameConductor {
                    first: 0,
                    second: 1,
                    ..
                }
            ),
            "{dup}"
        );
    }

    #[test]
    fn crossing_conductors_tapped_near_the_crossing_are_two() {
        let c1 = Line::straight(0.3, 40.0, 1.0);
        let c2 = Line::straight(-0.3, 160.0, 1.0);
        // They cross at u = 200, v = 100.
        let img = draw_scene(400, 200, &[c1, c2], 0.01, 0.7, 12);
        let taps = [[180.0, c1.v_at(180.0) - 3.0], [220.0, c2.v_at(220.0) - 3.0]];
        let a = adsorb_all(&img, &taps, &[], &cfg()).unwrap();
        assert!((a[0].slope() - 0.3).abs() < 0.05 && (a[1].slope() + 0.3).abs() < 0.05);
    }
}
