//! Tracking and prompt figures on simulator presets (the numbers in docs/tracking.md).
//!
//! ```text
//! cargo run --release -p gallop-eval --example track_sim -- track PRESET [FRAMES] [SEED] [line|single|hough]
//! cargo run --release -p gallop-eval --example track_sim -- prompts PRESET,PRESET,... [TAPS_PER_CONDUCTOR] [MAX_OFFSET_PX]
//! ```
//!
//! `track`: taps every conductor on frame 0 at its truth centreline near the centre column,
//! 8 px off (below), tracks FRAMES analysed frames at 12.5 fps and prints per conductor the
//! share of frames present, raw and 1-px-tolerant IoU against the label masks, mean and
//! worst centreline distance to the truth (px), jitter (frame-to-frame scatter of the fitted
//! centreline's error at fixed columns, px), ID switches (changes of the truth label most of
//! the mask lies on) and re-acquisitions. `prompts`: taps at random columns, offset across
//! the conductor uniformly up to MAX_OFFSET_PX, and the share whose P_center lies within
//! 5 px of that conductor's true centreline. This is a development tool; `gallop eval` is
//! the product's evaluation.

use gallop_capture::{Frame, Pixels};
use gallop_eval::metrics::{centreline_distance_px, mask_score};
use gallop_eval::{Operator, Sighting};
use gallop_pipeline::{prompts_for, SessionConfig, TrackSession};
use gallop_prompt::{adsorb, adsorb_all, AdsorbConfig};
use gallop_segment::{HoughFactory, LineConfig, LineFactory, SegmenterFactory};
use gallop_sim::{Scene, Simulation};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    match args.get(1).map(String::as_str) {
        Some("track") => track(&args[2..]),
        Some("prompts") => prompts(&args[2..]),
        _ => eprintln!("usage: track_sim track PRESET [FRAMES] [SEED] [MODE] | prompts PRESETS [TAPS] [MAX_OFFSET]"),
    }
}

fn v_at(line: &[[f64; 2]], u: f64) -> Option<f64> {
    line.windows(2)
        .find(|w| w[0][0] <= u && w[1][0] > u)
        .map(|w| w[0][1] + (u - w[0][0]) / (w[1][0] - w[0][0]) * (w[1][1] - w[0][1]))
}

fn track(args: &[String]) {
    let name = args.first().map_or("lianyungang", String::as_str);
    let n_frames: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(60);
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1);
    let mode = args.get(3).map_or("line", String::as_str);
    let scene = Scene::preset(name, seed).expect("preset");
    let sim = Simulation::new(&scene).expect("scene");
    let mut rgb = Default::default();
    let mut labels = Default::default();
    sim.render(0, &mut rgb, Some(&mut labels));
    let frame0 = Frame::new(0, 0.0, Pixels::Rgb8(rgb.clone()));
    let op = Operator::centre(15.0, 8.0).taps(&Sighting::of_simulation(&sim));
    let (clicks, ids) = (op.taps.clicks_px, op.conductors);
    let taps = match adsorb_all(frame0.luma(), &clicks, &[], &AdsorbConfig::default()) {
        Ok(t) => t,
        Err(e) => {
            println!("{name}: adsorption failed: {e}");
            return;
        }
    };
    let prompts: Vec<_> = taps.iter().map(|t| prompts_for(t, &[])).collect();
    let factory: Box<dyn SegmenterFactory> = match mode {
        "single" => Box::new(LineFactory::new(LineConfig::single_frame())),
        "hough" => Box::new(HoughFactory::default()),
        _ => Box::new(LineFactory::default()),
    };
    let (mut s, _) = match TrackSession::start(
        factory.as_ref(),
        &frame0,
        &prompts,
        SessionConfig::default(),
    ) {
        Ok(x) => x,
        Err(e) => {
            println!("{name}: init failed: {e}");
            return;
        }
    };
    let m = ids.len();
    let (mut iou, mut tiou, mut cd) = (vec![0.0; m], vec![0.0; m], vec![0.0; m]);
    let mut cdmax = vec![0.0f64; m];
    let (mut present, mut ncl, mut switches) = (vec![0usize; m], vec![0usize; m], vec![0usize; m]);
    let mut dominant: Vec<Option<usize>> = vec![None; m];
    let mut errs: Vec<Vec<Vec<f64>>> = vec![Vec::new(); m];
    let mut frames = 0usize;
    for k in 1..=n_frames {
        let fi = 2 * k;
        if fi >= sim.frame_count() {
            break;
        }
        sim.render(fi, &mut rgb, Some(&mut labels));
        let frame = Frame::new(fi, sim.time_s(fi), Pixels::Rgb8(rgb.clone()));
        let r = s.step(&frame).expect("track");
        frames += 1;
        for (j, &c) in ids.iter().enumerate() {
            let o = &r.conductors[j];
            let sc = mask_score(&o.output.mask, &labels, (c + 1) as u8, 1);
            // Undefined (both masks empty) counts as 1, as this tool always did.
            iou[j] += sc.iou().unwrap_or(1.0);
            tiou[j] += sc.iou_tolerant().unwrap_or(1.0);
            present[j] += usize::from(o.output.present);
            let mut counts = [0usize; 256];
            for (p, l) in o.output.mask.as_raw().iter().zip(labels.as_raw()) {
                if *p != 0 {
                    counts[*l as usize] += 1;
                }
            }
            let dom = (1..256)
                .max_by_key(|&l| counts[l])
                .filter(|&l| counts[l] > 0)
                .map(|l| l - 1);
            if let (Some(a), Some(b)) = (dominant[j], dom) {
                switches[j] += usize::from(a != b);
            }
            if dom.is_some() {
                dominant[j] = dom;
            }
            let truth = sim.true_centreline_px(c, fi);
            if let Some(cl) = &o.centreline {
                if let Some(d) = centreline_distance_px(&cl.points_px, &truth) {
                    cd[j] += d;
                    ncl[j] += 1;
                }
                let e: Vec<f64> = (40..1240)
                    .step_by(40)
                    .map(|u| match (cl.v_at(u as f64), v_at(&truth, u as f64)) {
                        (Some(a), Some(b)) => a - b,
                        _ => f64::NAN,
                    })
                    .collect();
                let worst = cl
                    .points_px
                    .iter()
                    .filter_map(|p| v_at(&truth, p[0]).map(|t| (p[1] - t).abs()))
                    .fold(0.0, f64::max);
                cdmax[j] = cdmax[j].max(worst);
                errs[j].push(e);
            }
        }
    }
    println!("{name} (seed {seed}, {mode}): {frames} analysed frames, {m} conductors");
    for (j, &c) in ids.iter().enumerate() {
        let mut jit = Vec::new();
        for col in 0..30 {
            let v: Vec<f64> = errs[j]
                .iter()
                .filter_map(|e| e.get(col).copied())
                .filter(|x| x.is_finite())
                .collect();
            if v.len() > 3 {
                let mu = v.iter().sum::<f64>() / v.len() as f64;
                let var = v.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
                jit.push(var);
            }
        }
        let jitter = (jit.iter().sum::<f64>() / jit.len().max(1) as f64).sqrt();
        let nf = frames.max(1) as f64;
        println!(
            "  conductor {c}: present {}/{frames}  IoU {:.3}  tolerant IoU {:.3}  centreline {:.3} px (worst {:.2})  jitter {:.3} px  ID switches {}  re-acquired {}",
            present[j],
            iou[j] / nf,
            tiou[j] / nf,
            cd[j] / ncl[j].max(1) as f64,
            cdmax[j],
            jitter,
            switches[j],
            s.logs()[j].reacquisitions()
        );
    }
}

fn prompts(args: &[String]) {
    let names = args.first().map_or("lianyungang", String::as_str);
    let per: usize = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(20);
    let max_off: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(20.0);
    let (mut tot_ok, mut tot) = (0, 0);
    for name in names.split(',') {
        let scene = Scene::preset(name, 1).expect("preset");
        let sim = Simulation::new(&scene).expect("scene");
        let mut rgb = Default::default();
        sim.render(0, &mut rgb, None);
        let f = Frame::new(0, 0.0, Pixels::Rgb8(rgb));
        let (mut ok, mut n) = (0, 0);
        // A fixed xorshift sequence: the same taps every run.
        let mut state = 12345u64;
        let mut rnd = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % 1_000_000) as f64 / 1e6
        };
        for c in 0..sim.conductor_count() {
            let t = sim.true_centreline_px(c, 0);
            if t.len() < 20 {
                continue;
            }
            for _ in 0..per {
                let u = 100.0 + rnd() * 1080.0;
                let off = (rnd() * 2.0 - 1.0) * max_off;
                let Some(v) = v_at(&t, u).filter(|v| *v > 5.0 && *v < 715.0) else {
                    continue;
                };
                n += 1;
                if let Ok(a) = adsorb(
                    f.luma(),
                    0,
                    [u, (v + off).clamp(0.0, 719.0)],
                    &[],
                    &AdsorbConfig::default(),
                ) {
                    let d = centreline_distance_px(&t, &[a.centre_px]).unwrap_or(f64::INFINITY);
                    ok += usize::from(d <= 5.0);
                }
            }
        }
        println!(
            "{name:18} prompt accuracy {ok}/{n} = {:.1} % (taps up to {max_off} px off)",
            100.0 * ok as f64 / n.max(1) as f64
        );
        tot_ok += ok;
        tot += n;
    }
    println!(
        "all                prompt accuracy {tot_ok}/{tot} = {:.1} %",
        100.0 * tot_ok as f64 / tot.max(1) as f64
    );
}
