//! The metric definitions on tiny hand-made inputs: the evaluation's own checks and those
//! that came with the segment crate's copy of the mask and centreline scores (its conventions
//! of "1 when undefined" now read as `None`).

use super::*;
use image::{GrayImage, Luma};

fn row_mask(w: u32, h: u32, rows: &[u32], value: u8) -> GrayImage {
    let mut m = GrayImage::new(w, h);
    for &r in rows {
        for u in 0..w {
            m.put_pixel(u, r, Luma([value]));
        }
    }
    m
}

fn score(pred: &GrayImage, labels: &GrayImage, label: u8, tol: u32) -> MaskScore {
    score_mask(pred, labels, &LabelPixels::new(labels), label, tol)
}

#[test]
fn iou_raw_and_tolerant_on_hand_made_masks() {
    // Truth: conductor 0 (label 1) on row 10, 50 px long.
    let labels = row_mask(50, 20, &[10], 1);
    // Exact prediction: everything 1.
    let s = score(&row_mask(50, 20, &[10], 255), &labels, 1, 1);
    assert_eq!((s.iou(), s.iou_tolerant()), (Some(1.0), Some(1.0)));
    // One row off: raw 0, tolerant 1 (every pixel within 1 px of the other mask).
    let s = score(&row_mask(50, 20, &[11], 255), &labels, 1, 1);
    assert_eq!(s.iou(), Some(0.0));
    assert_eq!(s.iou_tolerant(), Some(1.0));
    assert_eq!(s.precision_tolerant(), Some(1.0));
    // Two rows off: out of tolerance too.
    let s = score(&row_mask(50, 20, &[12], 255), &labels, 1, 1);
    assert_eq!((s.iou(), s.iou_tolerant()), (Some(0.0), Some(0.0)));
    // Three rows predicted around the truth row: raw IoU 1/3, precision 1/3, recall 1;
    // tolerant: all 150 predicted and all 50 truth pixels matched.
    let s = score(&row_mask(50, 20, &[9, 10, 11], 255), &labels, 1, 1);
    assert!((s.iou().unwrap() - 1.0 / 3.0).abs() < 1e-12);
    assert!((s.precision().unwrap() - 1.0 / 3.0).abs() < 1e-12);
    assert_eq!(s.recall(), Some(1.0));
    assert_eq!(s.iou_tolerant(), Some(1.0));
    // Zero tolerance makes the tolerant scores the raw ones.
    let s = score(&row_mask(50, 20, &[9, 10, 11], 255), &labels, 1, 0);
    assert!((s.iou_tolerant().unwrap() - s.iou().unwrap()).abs() < 1e-12);
    // Half the truth predicted: IoU 0.5, precision 1, recall 0.5.
    let mut half = GrayImage::new(50, 20);
    for u in 0..25 {
        half.put_pixel(u, 10, Luma([255]));
    }
    let s = score(&half, &labels, 1, 0);
    assert_eq!(
        (s.iou(), s.precision(), s.recall()),
        (Some(0.5), Some(1.0), Some(0.5))
    );
    // Nothing predicted: IoU 0, precision undefined, recall 0.
    let s = score(&GrayImage::new(50, 20), &labels, 1, 1);
    assert_eq!(
        (s.iou(), s.precision(), s.recall()),
        (Some(0.0), None, Some(0.0))
    );
    // Neither: undefined, not 1.
    let s = score(&GrayImage::new(50, 20), &labels, 2, 1);
    assert_eq!(s.iou(), None);
}

#[test]
fn identity_follows_the_label_most_pixels_touch() {
    // Conductor 0 (label 1) on row 5, conductor 1 (label 2) on row 15.
    let mut labels = row_mask(40, 20, &[5], 1);
    for u in 0..40 {
        labels.put_pixel(u, 15, Luma([2]));
    }
    let on_own = score(&row_mask(40, 20, &[5], 255), &labels, 1, 1);
    assert_eq!(on_own.identity(1), Some(1));
    let on_other = score(&row_mask(40, 20, &[16], 255), &labels, 1, 1);
    assert_eq!(on_other.identity(1), Some(2));
    assert_eq!(on_other.touches[2], 40);
    let on_nothing = score(&row_mask(40, 20, &[10], 255), &labels, 1, 1);
    assert_eq!(on_nothing.identity(1), None);
    // A tie goes to the tracker's own conductor.
    let both = score(&row_mask(40, 20, &[5, 15], 255), &labels, 1, 1);
    assert_eq!(both.identity(1), Some(1));
}

#[test]
fn an_id_switch_is_counted_at_each_change_of_identity() {
    let mut c = IdentityCounter::new(1);
    // On its own, lost for two frames (no identity), own again: no switch.
    for id in [Some(1), None, None, Some(1)] {
        c.push(id);
    }
    assert_eq!(c.switches(), 0);
    // Jumps to conductor 2 for three frames (one of them lost), then back: two switches.
    for id in [Some(2), None, Some(2), Some(1), Some(1)] {
        c.push(id);
    }
    assert_eq!(c.switches(), 2);
    assert_eq!(c.frames_on_other(), 3);
}

#[test]
fn jitter_of_a_known_signal() {
    // The fitted line is the truth plus a constant bias of 0.7 px and an alternating
    // +-0.2 px wobble: the bias is removed, the jitter is the wobble's standard deviation
    // (sample form over 40 frames: 0.2 sqrt(40/39)).
    let truth: Vec<[f64; 2]> = (0..=100)
        .map(|u| [u as f64, 50.0 + 0.1 * u as f64])
        .collect();
    let mut j = JitterAccumulator::spread(0.0, 100.0, 8);
    for k in 0..40 {
        let wobble = if k % 2 == 0 { 0.2 } else { -0.2 };
        let fit = |u: f64| Some(50.0 + 0.1 * u + 0.7 + wobble);
        j.push(Some(&fit), &truth);
    }
    let want = 0.2 * (40.0f64 / 39.0).sqrt();
    assert!((j.jitter_px().unwrap() - want).abs() < 1e-9);
    assert!((j.bias_px().unwrap() - 0.7).abs() < 1e-9);
    // Frames without a centreline count against the columns: seen on 3 of 10 frames is
    // too few to call a jitter.
    let mut few = JitterAccumulator::spread(0.0, 100.0, 4);
    for k in 0..10 {
        let fit = |u: f64| Some(50.0 + 0.1 * u);
        few.push(
            (k < 3).then_some(&fit as &dyn Fn(f64) -> Option<f64>),
            &truth,
        );
    }
    assert_eq!(few.jitter_px(), None);
}

#[test]
fn recovery_counts_video_frames_from_the_end_of_the_occlusion() {
    // Analysed every 2nd frame at 25 fps; occlusions end at 1.0 s and 3.0 s.
    let mut r = RecoveryCounter::new(&[1.0, 3.0, 9.0]);
    for idx in (0..100).step_by(2) {
        let t = idx as f64 / 25.0;
        // Bad from frame 20 to 29 (t 0.8..1.16), good otherwise.
        let good = !(20..30).contains(&idx);
        r.push(idx, t, good);
    }
    // First frame after 1.0 s is 26 (1.04 s); good again at 30: 4 frames. After 3.0 s
    // (frame 76) it is good at once: 0. The clip ends (3.96 s) before 9.0 s: None.
    assert_eq!(r.recoveries(), vec![Some(4), Some(0), None]);
}

#[test]
fn centreline_distance_is_perpendicular_and_limited_to_the_overlap() {
    let fitted: Vec<[f64; 2]> = (0..11).map(|i| [i as f64 * 10.0, 5.0]).collect();
    let truth: Vec<[f64; 2]> = (0..30).map(|i| [i as f64 * 5.0, 6.5]).collect();
    assert!((centreline_distance_px(&fitted, &truth).unwrap() - 1.5).abs() < 1e-12);
    assert!(centreline_distance_px(&fitted, &[[500.0, 1.0]]).is_none());
    // A 45-degree line offset by 1 px vertically is 1/sqrt 2 px away.
    let diag: Vec<[f64; 2]> = (0..11).map(|i| [i as f64, i as f64]).collect();
    let t: Vec<[f64; 2]> = (2..8).map(|i| [i as f64, i as f64 + 1.0]).collect();
    let d = centreline_distance_px(&diag, &t).unwrap();
    assert!((d - 0.5f64.sqrt()).abs() < 1e-12);
}

// From gallop-segment's metrics (its `mask_score` returned 1 for undefined ratios).

fn line_mask(w: u32, h: u32, row: u32, value: u8) -> GrayImage {
    let mut m = GrayImage::new(w, h);
    for u in 0..w {
        m.put_pixel(u, row, Luma([value]));
    }
    m
}

#[test]
fn a_one_row_shift_is_zero_raw_and_one_tolerant() {
    let truth = line_mask(50, 20, 10, 3);
    let pred = line_mask(50, 20, 11, 255);
    let s = mask_score(&pred, &truth, 3, 1);
    assert_eq!(s.iou(), Some(0.0));
    assert_eq!(s.iou_tolerant(), Some(1.0));
    let same = mask_score(&line_mask(50, 20, 10, 255), &truth, 3, 0);
    assert_eq!((same.iou(), same.iou_tolerant()), (Some(1.0), Some(1.0)));
    // Other labels are not this object's truth (no truth: recall undefined, was 1).
    let s = mask_score(&pred, &truth, 2, 1);
    assert_eq!(
        (s.truth_px, s.recall(), s.precision()),
        (0, None, Some(0.0))
    );
}

#[test]
fn half_overlap() {
    let truth = line_mask(40, 10, 5, 1);
    let mut pred = GrayImage::new(40, 10);
    for u in 0..20 {
        pred.put_pixel(u, 5, Luma([255]));
    }
    let s = mask_score(&pred, &truth, 1, 0);
    let (iou, precision, recall) = (s.iou().unwrap(), s.precision(), s.recall().unwrap());
    assert!((iou - 0.5).abs() < 1e-12 && precision == Some(1.0) && (recall - 0.5).abs() < 1e-12);
}

#[test]
fn centreline_distance() {
    let fitted: Vec<[f64; 2]> = (0..11).map(|i| [i as f64 * 10.0, 5.0]).collect();
    let truth: Vec<[f64; 2]> = (0..30).map(|i| [i as f64 * 5.0, 6.5]).collect();
    assert!((centreline_distance_px(&fitted, &truth).unwrap() - 1.5).abs() < 1e-12);
    assert!(centreline_distance_px(&fitted, &[[500.0, 1.0]]).is_none());
}

#[test]
fn centreline_distance_sums_the_truth_in_u_order() {
    // The segment crate's copy sorted the truth by u before summing; the one definition does
    // too, so a truth listed backwards gives the very same bits.
    let fitted: Vec<[f64; 2]> = (0..11).map(|i| [i as f64 * 10.0, 0.1 * i as f64]).collect();
    let truth: Vec<[f64; 2]> = (0..37)
        .map(|i| [i as f64 * 2.7, 0.3 + 0.01 * (i * i) as f64])
        .collect();
    let backwards: Vec<[f64; 2]> = truth.iter().rev().copied().collect();
    assert_eq!(
        centreline_distance_px(&fitted, &truth).map(f64::to_bits),
        centreline_distance_px(&fitted, &backwards).map(f64::to_bits)
    );
}
