//! The line tracker on synthetic scenes.

use super::init::onto_seed_sub_line;
use super::*;
use gallop_imgproc::synth::{draw_scene, frame_from_luma, Line};

fn pos(p: [f64; 2]) -> PointPrompt {
    PointPrompt {
        u_px: p[0],
        v_px: p[1],
        positive: true,
    }
}

/// Mask IoU with a 1-px tolerance against the band of `line` (half width `half`).
/// Mask pixels farther than `tol_px` (rows) from every one of `lines`.
fn pixels_off_lines(mask: &GrayImage, lines: &[Line], tol_px: f64) -> usize {
    mask.enumerate_pixels()
        .filter(|(u, v, p)| {
            p.0[0] > 0
                && lines
                    .iter()
                    .all(|l| (*v as f64 - l.v_at(*u as f64)).abs() > tol_px)
        })
        .count()
}

fn tolerant_hits(mask: &GrayImage, line: &Line) -> (f64, f64) {
    let (mut inside, mut total) = (0usize, 0usize);
    for (u, v, p) in mask.enumerate_pixels() {
        if p.0[0] > 0 {
            total += 1;
            if (v as f64 - line.v_at(u as f64)).abs() <= 0.5 * line.width_px + 1.0 {
                inside += 1;
            }
        }
    }
    let cols = (0..mask.width())
        .filter(|&u| {
            let c = line.v_at(u as f64).round() as i64;
            (c - 1..=c + 1)
                .any(|v| v >= 0 && v < mask.height() as i64 && mask.get_pixel(u, v as u32).0[0] > 0)
        })
        .count();
    (
        inside as f64 / total.max(1) as f64,
        cols as f64 / mask.width() as f64,
    )
}

#[test]
fn tracks_a_galloping_line_through_frames() {
    let mut tracker = LineTracker::new(LineConfig::default(), 0);
    let line_at = |k: usize| {
        let t = k as f64 / 12.5;
        let mut l = Line::straight(0.02, 100.0, 1.2);
        l.poly[2] = 1e-4;
        l.amp_px = 25.0 * (2.0 * std::f64::consts::PI * 0.5 * t).sin();
        l.wavelength_px = 1280.0;
        l
    };
    for k in 0..20 {
        let l = line_at(k);
        let img = draw_scene(640, 240, &[l], 0.02, 0.7, k as u64);
        let f = frame_from_luma(k * 2, k as f64 / 12.5, &img);
        let out = if k == 0 {
            tracker.init(&f, &[pos([300.0, l.v_at(300.0)])]).unwrap()
        } else {
            tracker.track(&f).unwrap()
        };
        assert!(out.present, "frame {k} lost");
        let (precision, coverage) = tolerant_hits(&out.mask, &l);
        assert!(
            precision > 0.98 && coverage > 0.98,
            "frame {k}: {precision} {coverage}"
        );
    }
    assert_eq!(tracker.reacquisitions(), 0);
}

#[test]
fn reports_loss_and_reacquisition() {
    let mut tracker = LineTracker::new(LineConfig::default(), 0);
    let l = Line::straight(0.0, 80.0, 1.5);
    let present: Vec<bool> = (0..12)
        .map(|k| {
            let lines = if (4..8).contains(&k) { vec![] } else { vec![l] };
            let img = draw_scene(320, 160, &lines, 0.02, 0.7, k as u64);
            let f = frame_from_luma(k, k as f64 / 12.5, &img);
            let out = if k == 0 {
                tracker.init(&f, &[pos([100.0, 80.0])]).unwrap()
            } else {
                tracker.track(&f).unwrap()
            };
            assert_eq!(out.present, out.area_px() > 0);
            out.present
        })
        .collect();
    assert_eq!(
        present,
        [true, true, true, true, false, false, false, false, true, true, true, true]
    );
    assert_eq!(tracker.reacquisitions(), 1);
}

#[test]
fn keeps_its_conductor_through_a_crossing() {
    // Two conductors crossing in the middle, one moving up through the other.
    let mut trackers = [
        LineTracker::new(LineConfig::default(), 0),
        LineTracker::new(LineConfig::default(), 1),
    ];
    let lines_at = |k: usize| {
        let a = Line::straight(0.0, 60.0 + 4.0 * k as f64, 1.2);
        let b = Line::straight(0.0, 140.0 - 4.0 * k as f64, 2.0);
        [a, b]
    };
    for k in 0..20 {
        let ls = lines_at(k);
        let img = draw_scene(400, 200, &ls, 0.015, 0.7, k as u64);
        let f = frame_from_luma(k, k as f64 / 12.5, &img);
        for (i, t) in trackers.iter_mut().enumerate() {
            let out = if k == 0 {
                t.init(&f, &[pos([200.0, ls[i].v_at(200.0)])]).unwrap()
            } else {
                t.track(&f).unwrap()
            };
            // Near the crossing frame (k = 10) the two coincide; elsewhere each stays on its own.
            if out.present && (k as i64 - 10).abs() > 2 {
                let (precision, _) = tolerant_hits(&out.mask, &ls[i]);
                assert!(
                    precision > 0.95,
                    "frame {k}, conductor {i}: precision {precision}"
                );
            }
        }
    }
}

#[test]
fn single_frame_mode_loses_a_line_that_moves_away_from_the_tap() {
    let mut t = LineTracker::new(LineConfig::single_frame(), 0);
    let mut m = LineTracker::new(LineConfig::default(), 0);
    let mut lost_single = 0;
    for k in 0..12 {
        let l = Line::straight(0.0, 60.0 + 8.0 * k as f64, 1.2);
        let img = draw_scene(300, 200, &[l], 0.015, 0.7, k as u64);
        let f = frame_from_luma(k, k as f64 / 12.5, &img);
        let (a, b) = if k == 0 {
            let p = [pos([150.0, 60.0])];
            (t.init(&f, &p).unwrap(), m.init(&f, &p).unwrap())
        } else {
            (t.track(&f).unwrap(), m.track(&f).unwrap())
        };
        if !a.present {
            lost_single += 1;
        }
        assert!(b.present, "memory tracker lost frame {k}");
    }
    // The line is beyond the 40 px adsorption radius of the tap from frame 6 on.
    assert!(lost_single >= 5, "single-frame lost {lost_single} frames");
}

#[test]
fn a_bundle_is_tracked_as_one_conductor_centred_on_the_bundle() {
    // A four-conductor bundle seen from the side: four thin lines 5 px apart. The tap
    // lands on the outermost; the object is the bundle, centred between them.
    let lines_at = |k: usize| {
        let base = 60.0 + 1.5 * k as f64;
        [0.0, 5.0, 10.0, 15.0].map(|o| Line::straight(0.05, base + o, 0.9))
    };
    let ls = lines_at(0);
    let img = draw_scene(480, 160, &ls, 0.01, 0.7, 1);
    let f0 = frame_from_luma(0, 0.0, &img);
    let mut t = LineTracker::new(LineConfig::default(), 0);
    t.init(&f0, &[pos([240.0, ls[0].v_at(240.0)])]).unwrap();
    assert_eq!(t.sub_offsets.len(), 4, "offsets {:?}", t.sub_offsets);
    for k in 1..8 {
        let ls = lines_at(k);
        let f = frame_from_luma(
            k,
            k as f64 / 12.5,
            &draw_scene(480, 160, &ls, 0.01, 0.7, k as u64),
        );
        let out = t.track(&f).unwrap();
        let m = t.memory().last().unwrap();
        assert!(
            out.present,
            "frame {k}: offsets {:?} width {} contrast {} k {}",
            t.sub_offsets, m.width_px, m.contrast, t.smooth_k
        );
        let centre = |u: f64| ls[0].v_at(u) + 7.5;
        let cl =
            gallop_contour::fit_centreline(&out.mask, Some(f.luma()), &Default::default()).unwrap();
        for p in &cl.points_px {
            assert!((p[1] - centre(p[0])).abs() < 0.5, "frame {k}: {p:?}");
        }
        // Every painted pixel is on one of the sub-lines.
        let (precision, _) = tolerant_hits(&out.mask, &ls[0]);
        let off = pixels_off_lines(&out.mask, &ls, 1.5);
        assert!(
            off == 0 && precision > 0.2,
            "frame {k}: {off} pixels off the sub-lines"
        );
    }
}

#[test]
fn a_prompt_at_a_bundle_centre_starts_on_its_sub_lines() {
    // The adsorbed prompt of a bundle is its centre, in the sky between the sub-lines
    // (here unevenly spaced, as a square bundle seen obliquely), with a steep snow streak
    // close by that a fresh adsorption would take (a 500 kV field clip, suqian).
    let lines_at = |k: usize| {
        let base = 60.0 + 1.5 * k as f64;
        [0.0, 4.9, 11.2, 16.1].map(|o| Line::straight(0.05, base + o, 1.2))
    };
    let centre = |ls: &[Line; 4], u: f64| ls.iter().map(|l| l.v_at(u)).sum::<f64>() / 4.0;
    let ls = lines_at(0);
    let mut streak = Line::straight(-6.0, 0.0, 1.5);
    streak.poly[0] = centre(&ls, 240.0) - 2.5 + 6.0 * 238.5;
    streak.u_range = [237.0, 240.0];
    let img = draw_scene(
        480,
        160,
        &[ls[0], ls[1], ls[2], ls[3], streak],
        0.01,
        0.7,
        4,
    );
    let f0 = frame_from_luma(0, 0.0, &img);
    let mut t = LineTracker::new(LineConfig::default(), 0);
    t.init(&f0, &[pos([240.0, centre(&ls, 240.0)])]).unwrap();
    assert_eq!(t.sub_offsets.len(), 4, "offsets {:?}", t.sub_offsets);
    for k in 1..6 {
        let ls = lines_at(k);
        let f = frame_from_luma(
            k,
            k as f64 / 12.5,
            &draw_scene(480, 160, &ls, 0.01, 0.7, 10 + k as u64),
        );
        let out = t.track(&f).unwrap();
        assert!(out.present, "frame {k} lost");
        // The tracked curve is the bundle's centre...
        let m = t.memory().last().unwrap();
        let worst = (20..460)
            .map(|u| (m.curve.eval(u as f64) - centre(&ls, u as f64)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.2, "frame {k}: {worst} px off the bundle centre");
        // ...and so is the mask's centreline (all four sub-lines painted).
        let cl =
            gallop_contour::fit_centreline(&out.mask, Some(f.luma()), &Default::default()).unwrap();
        let mut d: Vec<f64> = cl
            .points_px
            .iter()
            .map(|p| (p[1] - centre(&ls, p[0])).abs())
            .collect();
        let median = gallop_imgproc::stats::median_in_place(&mut d);
        assert!(median < 0.3, "frame {k}: mask centreline {median} px off");
    }
}

#[test]
fn a_bundle_whose_spread_changes_along_the_image_is_painted_on_its_sub_lines() {
    // A square bundle seen obliquely: its sub-lines spread by a quarter more at one side
    // of the frame than at the other (the span is nearer there).
    let (u0, growth) = (320.0, 0.0004);
    let lines_at = |k: usize| {
        [-8.0, -3.0, 3.0, 8.0].map(|o: f64| {
            let mut l = Line::straight(0.05 + o * growth, 0.0, 1.2);
            l.poly[0] = 80.0 + 1.5 * k as f64 + o * (1.0 - growth * u0);
            l
        })
    };
    let ls = lines_at(0);
    let img = draw_scene(640, 180, &ls, 0.01, 0.7, 21);
    let f0 = frame_from_luma(0, 0.0, &img);
    let mut t = LineTracker::new(LineConfig::default(), 0);
    t.init(&f0, &[pos([u0, ls[0].v_at(u0)])]).unwrap();
    assert_eq!(t.sub_offsets.len(), 4, "offsets {:?}", t.sub_offsets);
    for k in 1..5 {
        let ls = lines_at(k);
        let f = frame_from_luma(
            k,
            k as f64 / 12.5,
            &draw_scene(640, 180, &ls, 0.01, 0.7, 30 + k as u64),
        );
        let out = t.track(&f).unwrap();
        assert!(out.present, "frame {k} lost");
        // Every painted pixel is on a sub-line, at both ends of the frame too.
        let off = pixels_off_lines(&out.mask, &ls, 1.2);
        assert_eq!(off, 0, "frame {k}: growth {}", t.sub_growth_per_px);
    }
}

#[test]
fn widths_are_deblurred() {
    // eq of a box of width w through a blur s, and back.
    for (w, s) in [(0.5, 0.75), (2.0, 0.75), (6.0, 0.75), (3.0, 1.2)] {
        let eq = w / statrs::function::erf::erf(w / (2.0 * std::f64::consts::SQRT_2 * s));
        assert!((deblurred_width(eq, s) - w).abs() < 1e-6, "w {w} s {s}");
    }
    assert_eq!(deblurred_width(1.0, 0.75), 0.0);
    // Measured on a drawn 5 px line (synth blurs by 0.7 px; 4x4 supersampling adds a
    // little): within a quarter pixel.
    let l = Line::straight(0.1, 50.0, 5.0);
    let img = draw_scene(200, 100, &[l], 0.005, 0.7, 3);
    let cols: Vec<(u32, f64)> = (10..190).map(|u| (u, l.v_at(u as f64))).collect();
    let u: Vec<f64> = cols.iter().map(|c| c.0 as f64).collect();
    let v: Vec<f64> = cols.iter().map(|c| c.1).collect();
    let curve = CurveModel::Polynomial { order: 1 }
        .fit(&u, &v, &vec![1.0; u.len()], [10.0, 189.0])
        .unwrap();
    let WidthMeasure {
        width_px: w,
        growth_per_px: growth,
        ..
    } = measure_width(
        &img,
        &curve,
        &cols,
        Polarities::one(Polarity::Dark),
        3.0,
        0.75,
        SubRows {
            offsets: &[0.0],
            scale: &|_| 1.0,
            width_at: &|_| 3.0,
        },
        None,
    );
    assert!(
        growth.abs() < 2e-4,
        "a straight line of one width: growth {growth}"
    );
    assert!((w - 5.0).abs() < 0.25, "measured {w}");
}

/// A conductor whose width changes along the image (6 px at the left, 4 px at the right,
/// on a parabola), drawn as 10-column pieces, with bright snow flakes on it and a dark
/// line (a lattice member) running close beside it over 60 columns; and the truth mask
/// by the simulator's rule.
fn tapering_scene(seed: u64) -> (LumaImage, GrayImage) {
    let (w, h) = (640u32, 160u32);
    let width = |u: f64| 4.0 + 2.0 * (1.0 - u / 640.0).powi(2);
    let mut lines: Vec<Line> = (0..64)
        .map(|k| {
            let mut l = Line::straight(0.05, 60.0, width(10.0 * k as f64 + 5.0));
            l.u_range = [10.0 * k as f64 - 0.5, 10.0 * k as f64 + 9.5];
            l
        })
        .collect();
    // A lattice member behind it, crossing steeply at column 320.
    let mut member = Line::straight(3.0, 76.0 - 3.0 * 320.0, 3.0);
    member.u_range = [300.0, 340.0];
    lines.push(member);
    let mut img = draw_scene(w, h, &lines, 0.01, 0.7, seed);
    for k in 0..6 {
        let u = 50.0 + 97.0 * k as f64 + seed as f64;
        gallop_imgproc::synth::blob(&mut img, [u, lines[0].v_at(u) + 1.0], 2.5, 0.3);
    }
    let truth = GrayImage::from_fn(w, h, |u, v| {
        let d = (v as f64 - lines[0].v_at(u as f64)).abs() / (1.0f64 + 0.05 * 0.05).sqrt();
        image::Luma([if d <= (0.5 * width(u as f64)).max(0.5) {
            255
        } else {
            0
        }])
    });
    (img, truth)
}

fn raw_iou(mask: &GrayImage, truth: &GrayImage) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (a, b) in mask.as_raw().iter().zip(truth.as_raw()) {
        inter += usize::from(*a > 0 && *b > 0);
        union += usize::from(*a > 0 || *b > 0);
    }
    inter as f64 / union.max(1) as f64
}

#[test]
fn a_wide_conductor_is_painted_with_its_width_along_the_image() {
    let mut t = LineTracker::new(LineConfig::default(), 0);
    for k in 0..8 {
        let (img, truth) = tapering_scene(k);
        let f = frame_from_luma(k as usize, k as f64 / 12.5, &img);
        let out = if k == 0 {
            t.init(&f, &[pos([320.0, 76.0])]).unwrap()
        } else {
            t.track(&f).unwrap()
        };
        assert!(t.half_depth.is_some(), "measured from its edges");
        let iou = raw_iou(&out.mask, &truth);
        // A 4-6 px line: one width grown linearly, or edges moved by the flakes and the
        // member, cost several per cent; the memory's profile leaves quantisation only.
        assert!(iou > 0.97, "frame {k}: raw IoU {iou}");
        if k >= 2 {
            let p = t.width_profile.as_ref().unwrap();
            for u in [20.0, 320.0, 620.0] {
                let want = 4.0 + 2.0 * (1.0 - u / 640.0f64).powi(2);
                assert!(
                    (p.at(u) - want).abs() < 0.12,
                    "frame {k}, u {u}: {}",
                    p.at(u)
                );
            }
        }
    }
}

#[test]
fn half_depth_widths_are_deblurred() {
    // The blur widens a 3 px bar's half-depth width by a tenth of a pixel, a 4 px one's
    // by a hundredth; the table takes it out.
    assert!((half_depth_width(3.0, 0.75) - 3.09).abs() < 0.01);
    assert!((half_depth_width(4.0, 0.75) - 4.01).abs() < 0.01);
    let t = HalfDepthTable::new(0.75);
    for w in [0.6, 1.5, 3.0, 5.37, 12.0] {
        assert!(
            (t.width(half_depth_width(w, 0.75)) - w).abs() < 0.01,
            "w {w}"
        );
    }
    assert_eq!(t.width(1.0), 0.0, "narrower than the blur itself");
}

#[test]
fn a_conductor_leaving_over_the_top_is_painted_to_the_border() {
    // 6 px wide, rising to the top border at column 200; a second one ends in the frame
    // (at a tower, say) and is not painted beyond its end.
    let rising = Line::straight(-0.2, 40.0, 6.0);
    let mut ending = Line::straight(0.0, 100.0, 6.0);
    ending.u_range = [-1.0, 300.0];
    let mut t = [
        LineTracker::new(LineConfig::default(), 0),
        LineTracker::new(LineConfig::default(), 1),
    ];
    for k in 0..4 {
        let img = draw_scene(400, 140, &[rising, ending], 0.01, 0.7, k);
        let f = frame_from_luma(k as usize, k as f64 / 12.5, &img);
        let outs: Vec<SegmentOutput> = if k == 0 {
            vec![
                t[0].init(&f, &[pos([60.0, rising.v_at(60.0)])]).unwrap(),
                t[1].init(&f, &[pos([150.0, 100.0])]).unwrap(),
            ]
        } else {
            t.iter_mut().map(|x| x.track(&f).unwrap()).collect()
        };
        // Where the rising line's band still reaches into the frame (to column 215),
        // its pixels are painted.
        let (mut want, mut got) = (0, 0);
        for u in 170..=215u32 {
            for v in 0..140u32 {
                let d = (v as f64 - rising.v_at(u as f64)).abs() / (1.04f64).sqrt();
                if d <= 3.0 {
                    want += 1;
                    got += usize::from(outs[0].mask.get_pixel(u, v).0[0] > 0);
                }
            }
        }
        let last = t[0].memory().last().unwrap().u_range;
        assert!(
            got as f64 >= 0.9 * want as f64,
            "frame {k}: {got} of {want}, support {last:?}"
        );
        let beyond = (305..400u32)
            .flat_map(|u| (0..140u32).map(move |v| (u, v)))
            .filter(|&(u, v)| outs[1].mask.get_pixel(u, v).0[0] > 0)
            .count();
        assert_eq!(beyond, 0, "frame {k}: painted past the end");
    }
}

#[test]
fn bad_prompts_and_frames_are_clear_errors() {
    let l = Line::straight(0.0, 50.0, 1.0);
    let img = draw_scene(100, 100, &[l], 0.01, 0.7, 1);
    let f = frame_from_luma(0, 0.0, &img);
    let mut t = LineTracker::new(LineConfig::default(), 2);
    assert!(matches!(t.track(&f), Err(SegmentError::NotInitialised)));
    let neg = PointPrompt {
        u_px: 50.0,
        v_px: 50.0,
        positive: false,
    };
    let e = t.init(&f, &[neg]).unwrap_err().to_string();
    assert!(e.contains("no positive prompt"), "{e}");
    let e = t.init(&f, &[pos([150.0, 50.0])]).unwrap_err().to_string();
    assert!(e.contains("outside the 100x100 frame"), "{e}");
    t.init(&f, &[pos([50.0, 50.0])]).unwrap();
    let small = frame_from_luma(1, 0.1, &draw_scene(80, 100, &[l], 0.01, 0.7, 2));
    assert!(matches!(
        t.track(&small),
        Err(SegmentError::FrameSize { .. })
    ));
}

#[test]
fn a_trace_that_hopped_to_a_neighbouring_sub_line_is_moved_back() {
    // A 4-bundle's trace from a seed on its second sub-line (offset 0) at u = 200: to the
    // right it takes up the sub-line above at u = 300 and the one below at u = 420; to the
    // left it takes up the lowest at u = 80. A step that matches no gap between sub-lines (a
    // kink of the line itself, 2.6 px at u = 500) is left as it is.
    let offsets = [-4.9, 0.0, 6.3, 11.1];
    let line = |u: f64| 300.0 + 0.05 * u + if u >= 500.0 { 2.6 } else { 0.0 };
    let on = |u: f64| match u {
        u if u < 80.0 => 11.1,
        u if (300.0..420.0).contains(&u) => -4.9,
        u if u >= 420.0 => 6.3,
        _ => 0.0,
    };
    // Where it hops at u = 300 the follower first lost the line for 25 columns and took it
    // up with a point between the two sub-lines, which is left out.
    let pts: Vec<[f64; 2]> = (0..640)
        .map(|u| u as f64)
        .filter(|u| !(300.0..325.0).contains(u))
        .map(|u| [u, line(u) + if u == 325.0 { -2.4 } else { on(u) }])
        .collect();
    let pts = onto_seed_sub_line(&pts, 200.0, &offsets, |_| 1.0);
    assert_eq!(pts.len(), 640 - 26);
    for p in &pts {
        assert!(
            (p[1] - line(p[0])).abs() < 1e-9,
            "u {}: {:.2} px off its sub-line",
            p[0],
            p[1] - line(p[0])
        );
    }
    // A single conductor (no gaps) is left alone.
    let single: Vec<[f64; 2]> = (0..100).map(|u| [u as f64, 10.0]).collect();
    assert_eq!(onto_seed_sub_line(&single, 50.0, &[0.0], |_| 1.0), single);
}
