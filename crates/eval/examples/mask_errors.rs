//! Where the line tracker's mask pixels differ from the simulator's labels (a development
//! tool for the raw-IoU figures of `gallop eval`).
//!
//! ```text
//! cargo run --release -p gallop-eval --example mask_errors -- PRESET [FRAMES] [SEED]
//! ```
//!
//! Taps as `track_sim track` (centre column, 8 px below), tracks FRAMES analysed frames at
//! 12.5 fps and prints per conductor the mean raw IoU and its error pixels by kind: false
//! positives in columns without any truth pixel ("extra columns") or beside the truth run
//! (above / below it), false negatives in columns without any predicted pixel ("missed
//! columns") or beside the predicted run; the histogram of (predicted - truth) run length per
//! column and the mean signed offset of the run centres; and, per tenth of the image width,
//! the mean truth and predicted run length and the truth pixels in missed columns. With
//! `MASK_ERRORS_DUMP=K`, video frame K and an overlay (truth only red, predicted only blue,
//! both green) are written to the temporary folder and its missed column ranges printed.

use gallop_capture::{Frame, Pixels};
use gallop_eval::metrics::mask_score;
use gallop_eval::{Operator, Sighting};
use gallop_pipeline::{prompts_for, ConductorFrame, FrameResult, SessionConfig, TrackSession};
use gallop_prompt::{adsorb_all, AdsorbConfig};
use gallop_segment::LineFactory;
use gallop_sim::{Scene, Simulation};
use image::{GrayImage, RgbImage};

#[derive(Default, Clone)]
struct Tally {
    iou: f64,
    frames: usize,
    fp_cols: usize,
    fp_above: usize,
    fp_below: usize,
    fn_cols: usize,
    fn_above: usize,
    fn_below: usize,
    truth_px: usize,
    /// Histogram of predicted - truth run length, -3..=3.
    dlen: [usize; 7],
    offset_sum: f64,
    offset_n: usize,
    /// Per tenth of the width: (truth length sum, predicted length sum, columns, missed truth px).
    fifth: [(f64, f64, usize, usize); 10],
    /// Columns whose truth run has a hole (another label or an occluder inside it).
    holes: usize,
    /// Per probe column ([`PROBE_COLS`]): (truth row, fitted centreline row) per frame.
    motion: [Vec<(f64, f64)>; 3],
    /// At the truth's amplitude station: its row as imaged (tripod shake included), as a
    /// still camera would image it, and the fitted centreline's row at the imaged column.
    station: Vec<[f64; 3]>,
}

/// Columns at which the fitted centreline's motion is compared with the truth's.
const PROBE_COLS: [f64; 3] = [320.0, 640.0, 960.0];

/// Row of polyline `line` (ordered by u) at column `u`.
fn v_at(line: &[[f64; 2]], u: f64) -> Option<f64> {
    line.windows(2)
        .find(|w| w[0][0] <= u && w[1][0] > u)
        .map(|w| w[0][1] + (u - w[0][0]) / (w[1][0] - w[0][0]) * (w[1][1] - w[0][1]))
}

/// Rows `[first, last]` and count of `value` pixels in column `u`.
fn run(img: &GrayImage, u: u32, pred: bool, value: u8) -> Option<(u32, u32, u32)> {
    let mut first = None;
    let mut last = 0;
    let mut n = 0;
    for v in 0..img.height() {
        let p = img.get_pixel(u, v).0[0];
        let hit = if pred { p != 0 } else { p == value };
        if hit {
            first.get_or_insert(v);
            last = v;
            n += 1;
        }
    }
    first.map(|f| (f, last, n))
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let name = args.get(1).map_or("close-range-snow", String::as_str);
    let n_frames: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(60);
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(1);
    let sim = Simulation::new(&Scene::preset(name, seed).expect("preset")).expect("scene");
    let (mut rgb, mut labels) = Default::default();
    sim.render(0, &mut rgb, Some(&mut labels));
    let f0 = Frame::new(0, 0.0, Pixels::Rgb8(rgb.clone()));
    let op = Operator::centre(15.0, 8.0).taps(&Sighting::of_simulation(&sim));
    let ids = op.conductors;
    let taps =
        adsorb_all(f0.luma(), &op.taps.clicks_px, &[], &AdsorbConfig::default()).expect("taps");
    let prompts: Vec<_> = taps.iter().map(|t| prompts_for(t, &[])).collect();
    let (mut s, _) = TrackSession::start(
        &LineFactory::default(),
        &f0,
        &prompts,
        SessionConfig::default(),
    )
    .expect("init");
    let mut t = vec![Tally::default(); ids.len()];
    let stations: Vec<f64> = sim
        .truth()
        .conductors
        .iter()
        .map(|c| c.amplitude_station_x_m)
        .collect();
    for k in 1..=n_frames {
        let fi = 2 * k;
        if fi >= sim.frame_count() {
            break;
        }
        sim.render(fi, &mut rgb, Some(&mut labels));
        let r = s
            .step(&Frame::new(fi, sim.time_s(fi), Pixels::Rgb8(rgb.clone())))
            .expect("track");
        if std::env::var("MASK_ERRORS_DUMP")
            .ok()
            .and_then(|v| v.parse::<usize>().ok())
            == Some(fi)
        {
            dump(fi, &rgb, &labels, &ids, &r);
        }
        for (j, &c) in ids.iter().enumerate() {
            t[j].add(&sim, fi, c, stations[c], &r.conductors[j], &labels);
        }
    }
    println!("{name} seed {seed}: {n_frames} analysed frames");
    for (j, &c) in ids.iter().enumerate() {
        t[j].print(c);
    }
}

/// Development aid: writes video frame `fi` and an overlay (truth only red, predicted only
/// blue, both green) to the temporary folder and prints the missed column ranges.
fn dump(fi: usize, rgb: &RgbImage, labels: &GrayImage, ids: &[usize], r: &FrameResult) {
    // Development aid: the frame with truth-only pixels red, predicted-only blue, both green.
    let mut img = rgb.clone();
    img.save(std::env::temp_dir().join("mask_errors_frame.png"))
        .expect("save");
    for (j, &c) in ids.iter().enumerate() {
        let m = &r.conductors[j].output.mask;
        for (u, v, p) in img.enumerate_pixels_mut() {
            let t = labels.get_pixel(u, v).0[0] == (c + 1) as u8;
            let q = m.get_pixel(u, v).0[0] != 0;
            match (t, q) {
                (true, true) => p.0 = [0, 200, 0],
                (true, false) => p.0 = [255, 0, 0],
                (false, true) => p.0 = [0, 0, 255],
                _ => {}
            }
        }
    }
    img.save(std::env::temp_dir().join("mask_errors_overlay.png"))
        .expect("save");
    for (j, &c) in ids.iter().enumerate() {
        let m = &r.conductors[j].output.mask;
        let missed: Vec<u32> = (0..labels.width())
            .filter(|&u| {
                run(labels, u, false, (c + 1) as u8).is_some() && run(m, u, true, 0).is_none()
            })
            .collect();
        let mut ranges: Vec<(u32, u32)> = Vec::new();
        for u in missed {
            match ranges.last_mut() {
                Some(r) if r.1 + 1 == u => r.1 = u,
                _ => ranges.push((u, u)),
            }
        }
        println!("frame {fi} conductor {c}: missed columns {ranges:?}");
    }
}

impl Tally {
    /// Adds one analysed frame of conductor `c`.
    fn add(
        &mut self,
        sim: &Simulation,
        fi: usize,
        c: usize,
        station_x_m: f64,
        o: &ConductorFrame,
        labels: &GrayImage,
    ) {
        let w = labels.width();
        let empty = GrayImage::new(labels.width(), labels.height());
        let mask = if o.output.present {
            &o.output.mask
        } else {
            &empty
        };
        let label = (c + 1) as u8;
        let tj = self;
        let mut truth_line = sim.true_centreline_px(c, fi);
        truth_line.sort_by(|a, b| a[0].total_cmp(&b[0]));
        let p = sim.conductor_world(c, sim.time_s(fi), station_x_m);
        let mut still = sim.camera_at(fi);
        still.pose = sim.gimbal_pose();
        if let (Some(a), Some(b)) = (sim.camera_at(fi).project(&p), still.project(&p)) {
            if let Some(fv) = o.centreline.as_ref().and_then(|cl| cl.v_at(a[0])) {
                tj.station.push([a[1], b[1], fv]);
            }
        }
        for (m, &u) in tj.motion.iter_mut().zip(&PROBE_COLS) {
            if let (Some(tv), Some(fv)) = (
                v_at(&truth_line, u),
                o.centreline.as_ref().and_then(|cl| cl.v_at(u)),
            ) {
                m.push((tv, fv));
            }
        }
        // Undefined (both masks empty) counts as 1, as this tool always did.
        tj.iou += mask_score(mask, labels, label, 0).iou().unwrap_or(1.0);
        tj.frames += 1;
        for u in 0..labels.width() {
            let tr = run(labels, u, false, label);
            let pr = run(mask, u, true, 0);
            match (tr, pr) {
                (None, None) => {}
                (None, Some(p)) => tj.fp_cols += p.2 as usize,
                (Some(q), None) => {
                    tj.fifth[((u as usize * 10) / w as usize).min(9)].3 += q.2 as usize;
                    tj.fn_cols += q.2 as usize;
                    tj.truth_px += q.2 as usize;
                }
                (Some(q), Some(p)) => {
                    tj.truth_px += q.2 as usize;
                    if q.1 - q.0 + 1 != q.2 {
                        tj.holes += 1;
                    }
                    tj.fp_above += q.0.saturating_sub(p.0) as usize;
                    tj.fp_below += p.1.saturating_sub(q.1) as usize;
                    tj.fn_above += p.0.saturating_sub(q.0) as usize;
                    tj.fn_below += q.1.saturating_sub(p.1) as usize;
                    let d = p.2 as i64 - q.2 as i64;
                    tj.dlen[(d.clamp(-3, 3) + 3) as usize] += 1;
                    tj.offset_sum += 0.5 * (p.0 + p.1) as f64 - 0.5 * (q.0 + q.1) as f64;
                    tj.offset_n += 1;
                    let f = ((u as usize * 10) / w as usize).min(9);
                    tj.fifth[f].0 += q.2 as f64;
                    tj.fifth[f].1 += p.2 as f64;
                    tj.fifth[f].2 += 1;
                }
            }
        }
    }

    /// Prints conductor `c`'s figures.
    fn print(&self, c: usize) {
        let tj = self;
        let pc = |x: usize| 100.0 * x as f64 / tj.truth_px.max(1) as f64;
        println!(
        "conductor {c}: raw IoU {:.3}; errors as % of truth px: FP extra cols {:.2}, above {:.2}, below {:.2}; FN missed cols {:.2}, above {:.2}, below {:.2}; holes {}",
        tj.iou / tj.frames.max(1) as f64,
        pc(tj.fp_cols),
        pc(tj.fp_above),
        pc(tj.fp_below),
        pc(tj.fn_cols),
        pc(tj.fn_above),
        pc(tj.fn_below),
        tj.holes
    );
        println!(
            "  run length pred - truth (-3..3): {:?}; mean centre offset {:+.3} px",
            tj.dlen,
            tj.offset_sum / tj.offset_n.max(1) as f64
        );
        let fifths: Vec<String> = tj
            .fifth
            .iter()
            .map(|f| {
                let n = f.2.max(1) as f64;
                format!("{:.2}/{:.2} ({})", f.0 / n, f.1 / n, f.3)
            })
            .collect();
        println!(
            "  truth/pred run length (missed px) by tenth of width: {}",
            fifths.join("  ")
        );
        if tj.station.len() > 10 {
            let p2p = |k: usize| {
                let (lo, hi) = tj
                    .station
                    .iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                        (a.min(x[k]), b.max(x[k]))
                    });
                hi - lo
            };
            let rms = |a: usize, b: usize| {
                (tj.station
                    .iter()
                    .map(|x| (x[a] - x[b]).powi(2))
                    .sum::<f64>()
                    / tj.station.len() as f64)
                    .sqrt()
            };
            println!(
            "  amplitude station: p2p imaged {:.2} px, still camera {:.2} px, fitted {:.2} px; rms shake {:.3} px, rms fitted - imaged {:.3} px",
            p2p(0),
            p2p(1),
            p2p(2),
            rms(0, 1),
            rms(2, 0)
        );
        }
        // The fitted centreline's motion against the truth's: a gain off 1 scales the
        // measured amplitude, scatter inflates its peak-to-trough.
        for (m, u) in tj.motion.iter().zip(PROBE_COLS) {
            if m.len() < 10 {
                continue;
            }
            let n = m.len() as f64;
            let mt = m.iter().map(|x| x.0).sum::<f64>() / n;
            let me = m.iter().map(|x| x.1 - x.0).sum::<f64>() / n;
            let sxx: f64 = m.iter().map(|x| (x.0 - mt).powi(2)).sum();
            let sxy: f64 = m.iter().map(|x| (x.0 - mt) * (x.1 - x.0 - me)).sum();
            let gain = sxy / sxx.max(1e-12);
            let resid = (m
                .iter()
                .map(|x| (x.1 - x.0 - me - gain * (x.0 - mt)).powi(2))
                .sum::<f64>()
                / n)
                .sqrt();
            let p2p = |f: &dyn Fn(&(f64, f64)) -> f64| {
                let (lo, hi) = m
                    .iter()
                    .map(f)
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
                        (a.min(x), b.max(x))
                    });
                hi - lo
            };
            println!(
            "  column {u}: truth p2p {:.2} px, fitted p2p {:.2} px, error {:+.3} px + {:+.4} x motion, scatter {:.3} px",
            p2p(&|x| x.0),
            p2p(&|x| x.1),
            me,
            gain,
            resid
        );
        }
    }
}
