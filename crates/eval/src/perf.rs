//! The measuring tools of the benchmarks: process CPU time and memory (Linux `/proc`), the
//! quantile (and median) of a sample, and the simulator's rendering speed (`gallop bench
//! render`). One copy for every bench outside the SAM2 crate; no unit test times anything.

use gallop_sim::{Scene, SimError, Simulation};
use image::{GrayImage, RgbImage};
use std::time::Instant;

/// This process's CPU time (user + system, all threads), seconds (Linux `/proc`). Read from
/// `/proc/self/stat` by hand: a dozen lines, no crate needed.
pub fn process_cpu_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are the 12th and 13th.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // /proc reports in USER_HZ, which is 100 on every Linux ABI.
    Some(ticks / 100.0)
}

/// Peak (`VmHWM`) and current (`VmRSS`) resident set size of this process, MB (Linux).
pub fn rss_mb() -> Option<(f64, f64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| -> Option<f64> {
        let line = status.lines().find(|l| l.starts_with(name))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / 1024.0)
    };
    Some((field("VmHWM:")?, field("VmRSS:")?))
}

/// The `q`-quantile of `values` (`q` in 0..=1): the sorted sample's element nearest to rank
/// `q (n - 1)`, no interpolation (so an even sample's median is its upper middle element); 0
/// for an empty sample.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(((v.len().max(1) as f64 - 1.0) * q.clamp(0.0, 1.0)).round() as usize)
        .copied()
        .unwrap_or(0.0)
}

/// The median of `values` as [`quantile`] defines it.
pub fn median(values: &[f64]) -> f64 {
    quantile(values, 0.5)
}

/// How fast a scene renders.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderSpeed {
    /// Frames rendered (after one warm-up frame).
    pub frames: usize,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Wall-clock seconds for those frames.
    pub wall_s: f64,
    /// Process CPU seconds (all threads) for those frames, when the OS reports it.
    pub cpu_s: Option<f64>,
    /// Seconds to build the per-clip static layers (once per clip, not per frame).
    pub static_s: f64,
    /// Whether label masks were rendered too.
    pub with_masks: bool,
}

impl RenderSpeed {
    /// Frames per second, wall clock.
    pub fn frames_per_s(&self) -> f64 {
        self.frames as f64 / self.wall_s
    }

    /// Milliseconds per frame, wall clock.
    pub fn ms_per_frame(&self) -> f64 {
        1e3 * self.wall_s / self.frames as f64
    }

    /// CPU milliseconds per frame (all threads together).
    pub fn cpu_ms_per_frame(&self) -> Option<f64> {
        self.cpu_s.map(|c| 1e3 * c / self.frames as f64)
    }

    /// Fraction of `threads` cores the process actually got while rendering (1 = the machine
    /// was otherwise idle; well below 1 = other processes competed for the cores).
    pub fn utilisation(&self, threads: usize) -> Option<f64> {
        self.cpu_s.map(|c| c / (self.wall_s * threads as f64))
    }

    /// Frames per second the same work would give with `threads` cores to itself: frames over
    /// CPU time per core. A bound, since rendering is not perfectly parallel.
    pub fn idle_frames_per_s(&self, threads: usize) -> Option<f64> {
        self.cpu_s
            .filter(|c| *c > 0.0)
            .map(|c| self.frames as f64 * threads as f64 / c)
    }
}

/// Renders `frames` frames of `scene` (spread over the clip) on `threads` threads (default:
/// rayon's global pool) and times them.
pub fn render_speed(
    scene: &Scene,
    frames: usize,
    with_masks: bool,
    threads: Option<usize>,
) -> Result<RenderSpeed, SimError> {
    match threads {
        None => render_speed_here(scene, frames, with_masks),
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()
            .map_err(|e| SimError::invalid("threads", n, e.to_string()))?
            .install(|| render_speed_here(scene, frames, with_masks)),
    }
}

/// Number of threads rendering uses by default.
pub fn default_threads() -> usize {
    rayon::current_num_threads()
}

fn render_speed_here(
    scene: &Scene,
    frames: usize,
    with_masks: bool,
) -> Result<RenderSpeed, SimError> {
    let sim = Simulation::new(scene)?;
    let t0 = Instant::now();
    sim.static_layers();
    let static_s = t0.elapsed().as_secs_f64();
    let mut rgb = RgbImage::new(1, 1);
    let mut labels = GrayImage::new(1, 1);
    let n = sim.frame_count();
    sim.render(0, &mut rgb, with_masks.then_some(&mut labels));
    let cpu0 = process_cpu_s();
    let t1 = Instant::now();
    for k in 0..frames {
        let frame = (k * 7919) % n;
        sim.render(frame, &mut rgb, with_masks.then_some(&mut labels));
    }
    let wall_s = t1.elapsed().as_secs_f64();
    let cpu_s = match (cpu0, process_cpu_s()) {
        (Some(a), Some(b)) => Some(b - a),
        _ => None,
    };
    Ok(RenderSpeed {
        frames,
        width: rgb.width(),
        height: rgb.height(),
        wall_s,
        cpu_s,
        static_s,
        with_masks,
    })
}
