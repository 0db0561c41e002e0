//! One scene's detections against its truth: which detection is which true conductor, what
//! was found, missed, invented, mislabelled and misnamed.
//!
//! A detection **matches** a true conductor when its centreline lies within [`MATCH_PX`] of
//! the true frame-0 centreline over most of the span: at least [`MATCH_SHARE`] of the true
//! centreline's points in the image are within [`MATCH_PX`] of the detected polyline, and at
//! least [`MATCH_SHARE`] of the detected points are within [`MATCH_PX`] of the true one (a
//! trace that leaves its conductor for a branch half way is not it). Each true conductor takes
//! its best match (largest shares first), one detection each; a detection that lies on a
//! conductor another detection already matched is a duplicate or a piece of it, matches
//! nothing and should not be measured.

use gallop_detect::{reference_rows_px, Detections, Label};
use gallop_imgproc::polyline::distance_to_polyline;
use serde::Serialize;

/// How far a detected centreline may lie from the true one and still be on it, px: the
/// operator's taps land within 5 px of the true centreline in the prompt-accuracy rule.
pub const MATCH_PX: f64 = 5.0;

/// The share of the true and of the detected centreline that must lie within [`MATCH_PX`] of
/// the other for a match: "most of the span".
pub const MATCH_SHARE: f64 = 0.7;

/// One true conductor on frame 0.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthLine {
    /// Scene conductor id.
    pub id: usize,
    /// Its label in the scene ("A", "ground").
    pub label: String,
    /// An earth wire rather than a phase.
    pub ground_wire: bool,
    /// Its frame-0 centreline, the points inside the image, px.
    pub points_px: Vec<[f64; 2]>,
}

/// What one scene's detections score.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SceneScore {
    /// Phase conductors in view in the truth.
    pub phases: usize,
    /// Of them, matched by a detection labelled `phase`.
    pub found: usize,
    /// The true labels of those not found.
    pub missed: Vec<String>,
    /// Detections labelled `phase` that match no true phase (a tree, a tower member, a
    /// ground wire, a piece or a duplicate of a phase), at their taps.
    pub false_conductors: Vec<[f64; 2]>,
    /// Ground wires in view in the truth.
    pub ground_wires: usize,
    /// Of them, matched by a detection labelled `ground_wire`.
    pub ground_wires_found: usize,
    /// Every detection, whatever its label.
    pub detections: usize,
    /// Detections whose label is the truth's (phase for a matched phase, ground_wire for a
    /// matched ground wire, not_conductor for everything else).
    pub labels_right: usize,
    /// Found phases whose rank in the detected names (A, B, C... top down) is not their true
    /// conductor's rank in the truth's spatial order among the found ones.
    pub misordered: usize,
    /// Per detection, in the detections' order: the scene id of the conductor it matches.
    pub matched: Vec<Option<usize>>,
}

/// The share of `a`'s points within [`MATCH_PX`] of polyline `b`.
fn share_near(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    if a.is_empty() {
        return 0.0;
    }
    let near = a
        .iter()
        .filter(|p| distance_to_polyline(**p, b) <= MATCH_PX)
        .count();
    near as f64 / a.len() as f64
}

/// Scores `found` against the true conductors `truth` (see the module doc).
pub fn score_scene(truth: &[TruthLine], found: &Detections) -> SceneScore {
    let d = &found.conductors;
    // (truth index, detection index, the smaller of the two shares).
    let mut pairs: Vec<(usize, usize, f64)> = Vec::new();
    for (t, tl) in truth.iter().enumerate() {
        if tl.points_px.len() < 2 {
            continue;
        }
        for (i, det) in d.iter().enumerate() {
            let cover = share_near(&tl.points_px, &det.centreline_px);
            let on = share_near(&det.centreline_px, &tl.points_px);
            if cover >= MATCH_SHARE && on >= MATCH_SHARE {
                pairs.push((t, i, cover.min(on)));
            }
        }
    }
    pairs.sort_by(|a, b| b.2.total_cmp(&a.2).then(a.0.cmp(&b.0)).then(a.1.cmp(&b.1)));
    let mut by_truth: Vec<Option<usize>> = vec![None; truth.len()];
    let mut matched: Vec<Option<usize>> = vec![None; d.len()];
    for (t, i, _) in pairs {
        if by_truth[t].is_none() && matched[i].is_none() {
            by_truth[t] = Some(i);
            matched[i] = Some(t);
        }
    }
    let in_view = |t: &TruthLine| t.points_px.len() >= 2;
    let mut s = SceneScore {
        detections: d.len(),
        ..SceneScore::default()
    };
    for (t, tl) in truth.iter().enumerate().filter(|(_, t)| in_view(t)) {
        let label = by_truth[t].map(|i| d[i].label);
        if tl.ground_wire {
            s.ground_wires += 1;
            s.ground_wires_found += usize::from(label == Some(Label::GroundWire));
        } else {
            s.phases += 1;
            if label == Some(Label::Phase) {
                s.found += 1;
            } else {
                s.missed.push(tl.label.clone());
            }
        }
    }
    for (i, det) in d.iter().enumerate() {
        let want = match matched[i].map(|t| truth[t].ground_wire) {
            Some(false) => Label::Phase,
            Some(true) => Label::GroundWire,
            None => Label::NotConductor,
        };
        s.labels_right += usize::from(det.label == want);
        if det.label == Label::Phase && want != Label::Phase {
            s.false_conductors.push(det.tap_px);
        }
    }
    s.misordered = misordered(truth, found, &matched);
    s.matched = matched.iter().map(|m| m.map(|t| truth[t].id)).collect();
    s
}

/// Found phases out of their true order: the detected phases that match a true phase, in the
/// detections' (named) order, against those true phases in the truth's spatial order (the
/// rule the detector and the report name by, on the true centrelines).
fn misordered(truth: &[TruthLine], found: &Detections, matched: &[Option<usize>]) -> usize {
    let hits: Vec<usize> = found
        .conductors
        .iter()
        .zip(matched)
        .filter(|(d, _)| d.label == Label::Phase)
        .filter_map(|(_, m)| *m)
        .filter(|&t| !truth[t].ground_wire)
        .collect();
    let lines: Vec<&[[f64; 2]]> = hits
        .iter()
        .map(|&t| truth[t].points_px.as_slice())
        .collect();
    let rows = reference_rows_px(&lines);
    let mut order: Vec<usize> = (0..hits.len()).collect();
    order.sort_by(|&a, &b| rows[a].total_cmp(&rows[b]));
    order
        .iter()
        .enumerate()
        .filter(|(rank, &k)| *rank != k)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_detect::classify::Features;
    use gallop_detect::Detection;
    use gallop_imgproc::ridge::Polarity;
    use gallop_imgproc::trace::LineLook;

    fn line(v0: f64, from: f64, to: f64) -> Vec<[f64; 2]> {
        let mut u = from;
        let mut out = Vec::new();
        while u <= to {
            out.push([u, v0 + 1e-4 * (u - 640.0).powi(2)]);
            u += 8.0;
        }
        out
    }

    fn truth(id: usize, label: &str, ground_wire: bool, v0: f64) -> TruthLine {
        TruthLine {
            id,
            label: label.into(),
            ground_wire,
            points_px: line(v0, 0.0, 1279.0),
        }
    }

    fn found(name: &str, label: Label, centreline_px: Vec<[f64; 2]>) -> Detection {
        Detection {
            name: name.into(),
            label,
            sub_conductors: 1,
            tap_px: centreline_px[centreline_px.len() / 2],
            centreline_px,
            width_px: 2.0,
            confidence: 0.9,
            reason: String::new(),
            polarity: Polarity::Dark,
            features: Features::default(),
            look: LineLook {
                polarity: Polarity::Dark,
                width_px: 2.0,
                contrast: 0.1,
                noise: 0.01,
                smooth_cols: 2,
            },
        }
    }

    fn detections(d: Vec<Detection>) -> Detections {
        Detections {
            conductors: d,
            image_size: [1280, 720],
            motion_frames: 25,
        }
    }

    #[test]
    fn exact_detections_are_all_found_and_none_is_false() {
        let t = vec![
            truth(0, "A", false, 100.0),
            truth(1, "B", false, 300.0),
            truth(2, "ground", true, 40.0),
        ];
        let d = detections(vec![
            found("G", Label::GroundWire, line(41.0, 0.0, 1279.0)),
            found("A", Label::Phase, line(102.0, 0.0, 1279.0)),
            found("B", Label::Phase, line(299.0, 30.0, 1200.0)),
            // A branch in a corner: no conductor there, rightly not one.
            found("x1", Label::NotConductor, line(650.0, 0.0, 200.0)),
        ]);
        let s = score_scene(&t, &d);
        assert_eq!((s.phases, s.found, s.missed.len()), (2, 2, 0), "{s:?}");
        assert!(s.false_conductors.is_empty(), "{s:?}");
        assert_eq!((s.ground_wires, s.ground_wires_found), (1, 1));
        assert_eq!((s.labels_right, s.detections), (4, 4));
        assert_eq!(s.misordered, 0);
        assert_eq!(s.matched, vec![Some(2), Some(0), Some(1), None]);
    }

    #[test]
    fn pieces_offsets_wrong_labels_and_swapped_names_are_counted() {
        let t = vec![
            truth(0, "A", false, 100.0),
            truth(1, "B", false, 300.0),
            truth(2, "C", false, 500.0),
        ];
        let d = detections(vec![
            // B and C named in the wrong order (C's line named first).
            found("A", Label::Phase, line(500.0, 0.0, 1279.0)),
            found("B", Label::Phase, line(300.0, 0.0, 1279.0)),
            // Half of A: a piece is not A.
            found("C", Label::Phase, line(100.0, 0.0, 600.0)),
            // 9 px under A all along: not on it.
            found("D", Label::Phase, line(109.0, 0.0, 1279.0)),
        ]);
        let s = score_scene(&t, &d);
        assert_eq!(s.found, 2, "{s:?}");
        assert_eq!(s.missed, vec!["A".to_string()]);
        assert_eq!(s.false_conductors.len(), 2);
        assert_eq!(s.labels_right, 2);
        assert_eq!(s.misordered, 2);
        // A conductor labelled as something else is missed, and that label is wrong.
        let d = detections(vec![found(
            "x1",
            Label::NotConductor,
            line(300.0, 0.0, 1279.0),
        )]);
        let s = score_scene(&t[1..2], &d);
        assert_eq!((s.found, s.missed.len(), s.labels_right), (0, 1, 0));
        assert!(s.false_conductors.is_empty());
    }
}
