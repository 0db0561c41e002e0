//! The tracker on the simulator's own scenes: a few dozen frames each (the full-clip figures
//! come from `gallop eval` and `examples/track_sim.rs`).

use gallop_capture::{Frame, Pixels};
use gallop_eval::metrics::{centreline_distance_px, mask_score};
use gallop_eval::{Operator, Sighting};
use gallop_pipeline::{prompts_for, SessionConfig, TrackSession};
use gallop_prompt::{adsorb, adsorb_all, AdsorbConfig};
use gallop_segment::LineFactory;
use gallop_sim::{Scene, Simulation};

/// Per conductor over the run: mean raw IoU, mean tolerant IoU, mean centreline distance
/// (px), frames present, label switches.
struct Scores {
    iou: Vec<f64>,
    tolerant: Vec<f64>,
    distance_px: Vec<f64>,
    present: Vec<usize>,
    switches: Vec<usize>,
    frames: usize,
}

fn run(preset: &str, frames: usize) -> Scores {
    run_from(preset, 1, frames, None)
}

/// As [`run`], with seed `seed`, from the given taps (default: each conductor's centre column,
/// 8 px below).
fn run_from(preset: &str, seed: u64, frames: usize, taps: Option<&[[f64; 2]]>) -> Scores {
    let sim = Simulation::new(&Scene::preset(preset, seed).unwrap()).unwrap();
    let (mut rgb, mut labels) = Default::default();
    sim.render(0, &mut rgb, Some(&mut labels));
    let f0 = Frame::new(0, 0.0, Pixels::Rgb8(rgb.clone()));
    let clicks: Vec<[f64; 2]> = match taps {
        Some(t) => t.to_vec(),
        None => {
            Operator::centre(15.0, 8.0)
                .taps(&Sighting::of_simulation(&sim))
                .taps
                .clicks_px
        }
    };
    let n = clicks.len();
    let taps = adsorb_all(f0.luma(), &clicks, &[], &AdsorbConfig::default()).unwrap();
    let prompts: Vec<_> = taps.iter().map(|t| prompts_for(t, &[])).collect();
    let (mut s, _) = TrackSession::start(
        &LineFactory::default(),
        &f0,
        &prompts,
        SessionConfig::default(),
    )
    .unwrap();
    let mut out = Scores {
        iou: vec![0.0; n],
        tolerant: vec![0.0; n],
        distance_px: vec![0.0; n],
        present: vec![0; n],
        switches: vec![0; n],
        frames,
    };
    let mut dominant: Vec<Option<u8>> = vec![None; n];
    for k in 1..=frames {
        let idx = 2 * k;
        sim.render(idx, &mut rgb, Some(&mut labels));
        let r = s
            .step(&Frame::new(idx, sim.time_s(idx), Pixels::Rgb8(rgb.clone())))
            .unwrap();
        for (c, o) in r.conductors.iter().enumerate() {
            let sc = mask_score(&o.output.mask, &labels, c as u8 + 1, 1);
            // Undefined (both masks empty) counts as 1, as these checks always did.
            out.iou[c] += sc.iou().unwrap_or(1.0) / frames as f64;
            out.tolerant[c] += sc.iou_tolerant().unwrap_or(1.0) / frames as f64;
            out.present[c] += usize::from(o.output.present);
            let truth = sim.true_centreline_px(c, idx);
            let d = o
                .centreline
                .as_ref()
                .and_then(|cl| centreline_distance_px(&cl.points_px, &truth))
                .unwrap_or(f64::INFINITY);
            out.distance_px[c] += d / frames as f64;
            let mut counts = [0usize; 256];
            for (p, l) in o.output.mask.as_raw().iter().zip(labels.as_raw()) {
                if *p != 0 {
                    counts[*l as usize] += 1;
                }
            }
            let dom = (1..=255u8)
                .max_by_key(|&l| counts[l as usize])
                .filter(|&l| counts[l as usize] > 0);
            if let (Some(a), Some(b)) = (dominant[c], dom) {
                out.switches[c] += usize::from(a != b);
            }
            if dom.is_some() {
                dominant[c] = dom;
            }
        }
    }
    out
}

#[test]
fn three_snowy_phases_are_tracked_to_a_tenth_of_a_pixel() {
    let s = run("lianyungang", 15);
    for c in 0..3 {
        assert_eq!(s.present[c], s.frames, "conductor {c} lost");
        assert!(
            s.tolerant[c] >= 0.95,
            "conductor {c}: tolerant IoU {}",
            s.tolerant[c]
        );
        assert!(
            s.distance_px[c] <= 0.2,
            "conductor {c}: {} px",
            s.distance_px[c]
        );
        assert_eq!(s.switches[c], 0);
    }
}

#[test]
fn crossing_conductors_keep_their_identity() {
    let s = run("crossing", 20);
    for c in 0..2 {
        assert_eq!(s.switches[c], 0, "conductor {c} switched");
        assert!(
            s.tolerant[c] >= 0.90,
            "conductor {c}: tolerant IoU {}",
            s.tolerant[c]
        );
        assert!(
            s.distance_px[c] <= 0.5,
            "conductor {c}: {} px",
            s.distance_px[c]
        );
    }
}

#[test]
fn a_crossing_sweeping_along_the_image_does_not_pull_the_far_conductor_over() {
    // `gallop eval`'s taps, at the left: the two conductors gallop out of phase, so their
    // crossing sweeps across hundreds of columns, and the far one's curve used to make a
    // detour onto the near one there (tolerant IoU 0.74, 4 ID switches per 500 frames).
    let s = run_from(
        "crossing",
        1,
        40,
        Some(&[[256.85, 318.42], [259.19, 366.08]]),
    );
    for c in 0..2 {
        assert_eq!(s.present[c], s.frames, "conductor {c} lost");
        assert_eq!(s.switches[c], 0, "conductor {c} switched");
        assert!(
            s.distance_px[c] <= 0.2,
            "conductor {c}: {} px",
            s.distance_px[c]
        );
    }
}

#[test]
fn close_range_conductors_score_on_raw_iou() {
    // 5-8 px wide, and a quarter wider at one side of the frame than at the other (the span
    // comes nearer): raw pixel IoU means something here, in falling snow too.
    for (preset, floor) in [("close-range", 0.95), ("close-range-snow", 0.92)] {
        let s = run(preset, 8);
        for (c, iou) in s.iou.iter().enumerate() {
            assert!(*iou >= floor, "{preset} conductor {c}: raw IoU {:?}", s.iou);
        }
    }
}

#[test]
fn taps_up_to_20_px_off_a_clear_conductor_are_adsorbed() {
    let sim = Simulation::new(&Scene::preset("table5-30", 1).unwrap()).unwrap();
    let mut rgb = Default::default();
    sim.render(0, &mut rgb, None);
    let f = Frame::new(0, 0.0, Pixels::Rgb8(rgb));
    let t = sim.true_centreline_px(0, 0);
    let mut ok = 0;
    for (i, off) in [-20.0, -14.0, -7.0, 0.0, 6.0, 13.0, 20.0]
        .iter()
        .enumerate()
    {
        let p = t[30 + 20 * i];
        let a = adsorb(
            f.luma(),
            0,
            [p[0], p[1] + off],
            &[],
            &AdsorbConfig::default(),
        )
        .unwrap();
        ok += usize::from(centreline_distance_px(&t, &[a.centre_px]).unwrap() <= 5.0);
    }
    assert_eq!(ok, 7);
}

#[test]
fn a_four_bundle_phase_is_tracked_from_its_centre() {
    // suqian: 500 kV four-bundles in strong wind and blowing snow; the prompt is the bundle's
    // centre, between its sub-conductors.
    let s = run("suqian", 10);
    for c in 0..2 {
        assert_eq!(s.present[c], s.frames, "conductor {c} lost");
        assert!(
            s.distance_px[c] <= 0.5,
            "conductor {c}: {} px",
            s.distance_px[c]
        );
        assert_eq!(s.switches[c], 0);
    }
}

#[test]
fn a_four_bundle_followed_onto_a_neighbouring_sub_line_is_centred_on_frame_0() {
    // suqian seed 1's upper 4-bundle: the init trace loses its sub-line at u ~ 875 and takes
    // up the one above, 4.9 px off. The centre then sat a sub-line's gap high over the right
    // quarter of frame 0, the memory's anchor, and the amplitude read 1.650 m for 1.600.
    let sim = Simulation::new(&Scene::preset("suqian", 1).unwrap()).unwrap();
    let mut rgb = Default::default();
    sim.render(0, &mut rgb, None);
    let f0 = Frame::new(0, 0.0, Pixels::Rgb8(rgb));
    for clicks in [[638.37, 349.17], [639.36, 339.6], [640.0, 331.0]] {
        let taps = adsorb_all(f0.luma(), &[clicks], &[], &AdsorbConfig::default()).unwrap();
        let prompts: Vec<_> = taps.iter().map(|t| prompts_for(t, &[])).collect();
        let (_, r) = TrackSession::start(
            &LineFactory::default(),
            &f0,
            &prompts,
            SessionConfig::default(),
        )
        .unwrap();
        let cl = r.conductors[0].centreline.as_ref().expect("a centreline");
        let truth = sim.true_centreline_px(0, 0);
        let worst = cl
            .points_px
            .iter()
            .filter_map(|p| {
                let i = truth.partition_point(|q| q[0] < p[0]);
                let (a, b) = (truth.get(i.checked_sub(1)?)?, truth.get(i)?);
                let t = (p[0] - a[0]) / (b[0] - a[0]).max(1e-9);
                Some((p[1] - (a[1] + t * (b[1] - a[1]))).abs())
            })
            .fold(0.0, f64::max);
        assert!(
            worst < 1.5,
            "tap {clicks:?}: {worst:.2} px off the bundle's centre"
        );
    }
}

#[test]
fn a_four_bundle_whose_tap_lands_between_its_inner_sub_lines_is_tracked_as_a_bundle() {
    // suqian seed 15's lower phase: the eval operator's tap adsorbs to a 9 px bar across the
    // bundle's inner pair, where no sub-line is found beside it. Tracked as one wide
    // conductor, its centre matched a sub-line's gap above or below the bundle frame by
    // frame (5-7 px off) and the amplitude read +61 %.
    let s = run_from(
        "suqian",
        15,
        20,
        Some(&[[640.443, 333.437], [640.572, 462.186]]),
    );
    for c in 0..2 {
        assert_eq!(s.present[c], s.frames, "conductor {c} lost");
        assert!(
            s.distance_px[c] <= 0.6,
            "conductor {c}: {} px",
            s.distance_px[c]
        );
    }
}

#[test]
fn a_four_bundle_whose_centre_pair_nearly_touches_is_held_through_its_troughs() {
    // wide-fittings' upper phase: a 4-bundle seen along its diagonal, two sub-conductors
    // almost on top of each other at its centre (5.3 px apart on frame 0, 4 px at the
    // trough). Followed as a 2-bundle with rigid offsets it was lost at every trough
    // (video frames 16-26 first).
    let s = run_from("wide-fittings", 1, 15, None);
    assert_eq!(s.present[0], s.frames, "the bundle was lost");
    assert!(s.distance_px[0] <= 1.0, "{} px", s.distance_px[0]);
}

#[test]
fn a_wire_is_followed_past_the_clamp_on_it() {
    // wide-fittings' lower wire (9 px) carries a clamp 27 px thick and 115 px long right of
    // the tap: the init trace stopped there, and the tracker, which searches 96 px beyond
    // what it has seen, never found the wire's right half (tolerant IoU 0.56). The mask is
    // painted across the clamp, where the truth's holds the wire too; what is left is the
    // wire behind the warning sphere at the image's edge, which nothing sees.
    let s = run_from("wide-fittings", 1, 15, None);
    assert_eq!(s.present[1], s.frames, "the wire was lost");
    assert!(s.tolerant[1] >= 0.9, "tolerant IoU {:.3}", s.tolerant[1]);
}

#[test]
fn a_wire_lit_over_part_of_its_length_is_followed_on_both_sides_of_its_turn() {
    // bright-wire's lowest phase: floodlit, brighter than the dusk sky, up to the middle of
    // the view, dark on the sky beyond, and unseen where it turns (it matches the sky
    // there). It was followed on its lit part only (tolerant IoU 0.55); the mask is painted
    // across the turn, where the truth's holds the wire too.
    let s = run_from("bright-wire", 1, 15, None);
    assert_eq!(s.present[2], s.frames, "the wire was lost");
    assert!(s.tolerant[2] >= 0.95, "tolerant IoU {:.3}", s.tolerant[2]);
    assert!(s.distance_px[2] <= 0.2, "{} px", s.distance_px[2]);
}

#[test]
fn a_tap_on_a_four_bundles_centre_is_taken_there() {
    // The natural tap on a 500 kV phase is the middle of its bundle, in the sky between the
    // sub-lines: on suqian seed 1's upper phase (still camera) the adsorption took a tangent
    // across the bundle, put the centre 5.6 px high on sub-lines that are not there, and the
    // tracker refused ("followed over 11 columns only").
    let mut scene = Scene::preset("suqian", 1).unwrap();
    scene.shake.rms_deg = 0.0;
    let sim = Simulation::new(&scene).unwrap();
    let mut rgb = Default::default();
    sim.render(0, &mut rgb, None);
    let f0 = Frame::new(0, 0.0, Pixels::Rgb8(rgb));
    for c in 0..2 {
        let truth = sim.true_centreline_px(c, 0);
        let at = |u: f64| {
            let i = truth
                .partition_point(|q| q[0] < u)
                .clamp(1, truth.len() - 1);
            let (a, b) = (truth[i - 1], truth[i]);
            a[1] + (u - a[0]) / (b[0] - a[0]).max(1e-9) * (b[1] - a[1])
        };
        for u in [560.0, 640.0, 720.0] {
            let tap = [u, at(u)];
            let taps = adsorb_all(f0.luma(), &[tap], &[], &AdsorbConfig::default()).unwrap();
            assert!(
                (taps[0].centre_px[1] - at(taps[0].centre_px[0])).abs() < 1.5,
                "conductor {c}, tap {tap:?} on the centre: adsorbed to {:?}",
                taps[0].centre_px
            );
            let prompts: Vec<_> = taps.iter().map(|t| prompts_for(t, &[])).collect();
            let started = TrackSession::start(
                &LineFactory::default(),
                &f0,
                &prompts,
                SessionConfig::default(),
            );
            assert!(
                started.is_ok(),
                "conductor {c}, tap {tap:?}: {:?}",
                started.err()
            );
        }
    }
}

#[test]
fn taps_beside_clutter_find_their_own_conductor() {
    // Taps of `gallop eval` that went astray: beside lianyungang's lowest phase the sky
    // darkens towards a cloud bank (the conductor read as a soft band and was set aside), and
    // 9.6 px off rapid-deformation's A a cloud's texture lies nearer to the tap than A does
    // (and B is 16 px away), and above close-range's lowest phase a tree crown's branches,
    // which a follower can hop along for a few hundred columns (but not as one smooth curve).
    for (preset, tap, conductor) in [
        ("lianyungang", [746.8, 660.0], 2),
        ("rapid-deformation", [1021.56, 413.75], 0),
        ("close-range", [660.7, 528.3], 2),
        ("close-range-snow", [781.6, 579.4], 2),
    ] {
        let sim = Simulation::new(&Scene::preset(preset, 1).unwrap()).unwrap();
        let mut rgb = Default::default();
        sim.render(0, &mut rgb, None);
        let f = Frame::new(0, 0.0, Pixels::Rgb8(rgb));
        let a = adsorb(f.luma(), 0, tap, &[], &AdsorbConfig::default()).unwrap();
        let d =
            centreline_distance_px(&sim.true_centreline_px(conductor, 0), &[a.centre_px]).unwrap();
        assert!(
            d < 1.0,
            "{preset}: {a:?} is {d} px off conductor {conductor}"
        );
    }
}
