//! What `ffprobe` says about `video.mp4`: its size, rates, frame count and every frame's
//! presentation timestamp, and the check of these against `capture.json`.

use crate::frames::{last_line, size_mismatch};
use crate::{meta::CaptureMeta, CaptureError};
use std::path::Path;
use std::process::{Command, Stdio};

/// What `ffprobe` reports about a video's first video stream.
#[derive(Debug, Clone, PartialEq)]
pub struct VideoProbe {
    /// Width of the decoded frames, pixels (after the rotation the file asks for).
    pub width_px: u32,
    /// Height of the decoded frames, pixels (after the rotation).
    pub height_px: u32,
    /// `r_frame_rate` as written, e.g. `30000/1001`: the stream's base rate.
    pub r_frame_rate: String,
    /// `avg_frame_rate` as written: frames over duration.
    pub avg_frame_rate: String,
    /// Frames in the stream (`nb_frames`, or the packets counted when the container does not
    /// say); `None` when neither is known.
    pub frame_count: Option<usize>,
    /// The frames' presentation timestamps, seconds, in presentation order (the packets'
    /// in the stream's time base, less those the container marks discarded); empty when the
    /// probe did not list them or a packet has none.
    pub stamps_s: Vec<f64>,
    /// The container's (or else the stream's) `creation_time` tag as written, when it has
    /// one: most cameras and phones write the recording's start there (ISO 8601, UTC).
    pub creation_time: Option<String>,
}

/// Relative difference between capture.json's fps and the video's rate that is still the same
/// rate: NTSC rates written as round numbers (29.97 as 30, 23.976 as 24) differ by 0.1 %,
/// which moves a measured frequency by 0.1 %, far inside its tolerance; 25 vs 29.97 is 20 %.
pub const FPS_TOLERANCE: f64 = 2e-3;

impl VideoProbe {
    /// Parses ffprobe's JSON (`-of json`, the entries of [`probe_video`]).
    pub fn parse(json: &str) -> Result<Self, String> {
        let v: serde_json::Value = serde_json::from_str(json)
            .map_err(|e| format!("ffprobe's output is not the JSON expected ({e})"))?;
        let Some(stream) = v.get("streams").and_then(|s| s.get(0)) else {
            return Err("has no video stream".into());
        };
        let dim = |key: &str| -> Result<u32, String> {
            stream
                .get(key)
                .and_then(|x| x.as_u64())
                .filter(|&x| x > 0)
                .and_then(|x| u32::try_from(x).ok())
                .ok_or_else(|| format!("ffprobe gives no usable {key} for its video stream"))
        };
        let (mut width_px, mut height_px) = (dim("width")?, dim("height")?);
        let text = |key: &str| {
            stream
                .get(key)
                .and_then(|x| x.as_str())
                .unwrap_or("")
                .to_string()
        };
        // A phone held upright stores landscape frames and a display rotation, which ffmpeg
        // applies when decoding: the frames gallop sees are the rotated ones.
        let rotation = stream
            .get("side_data_list")
            .and_then(|l| l.as_array())
            .and_then(|l| l.iter().find_map(|d| d.get("rotation")?.as_f64()))
            .or_else(|| stream.get("tags")?.get("rotate")?.as_str()?.parse().ok());
        if let Some(r) = rotation {
            if r.is_finite() && (r.round() as i64).rem_euclid(180) == 90 {
                std::mem::swap(&mut width_px, &mut height_px);
            }
        }
        let count = |key: &str| text(key).parse::<usize>().ok();
        let stamps_s = packet_stamps_s(&v, &text("time_base"));
        let listed = (!stamps_s.is_empty()).then_some(stamps_s.len());
        Ok(VideoProbe {
            width_px,
            height_px,
            r_frame_rate: text("r_frame_rate"),
            avg_frame_rate: text("avg_frame_rate"),
            frame_count: count("nb_frames")
                .or_else(|| count("nb_read_packets"))
                .or(listed),
            stamps_s,
            creation_time: v
                .get("format")
                .and_then(|f| f.get("tags"))
                .and_then(|t| t.get("creation_time"))
                .or_else(|| stream.get("tags")?.get("creation_time"))
                .and_then(|t| t.as_str())
                .map(str::to_string),
        })
    }

    /// The frame rate of the timestamps, the nominal rate of a stream with dropped frames or
    /// a wandering clock (whose `r_frame_rate` and `avg_frame_rate` then say something else);
    /// `None` without two timestamps. Each frame is put on its slot of the grid of the median
    /// interval (a gap of two intervals is a lost frame; jitter under half an interval keeps a
    /// frame on its slot), and the rate is the least-squares slope of the stamps over the
    /// slots: a median interval alone reads a jittered clock's rate off by percents.
    pub fn timestamp_rate_fps(&self) -> Option<f64> {
        let ts = &self.stamps_s;
        let mut d: Vec<f64> = ts.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return None;
        }
        d.sort_by(f64::total_cmp);
        let step = d[d.len() / 2];
        if step.is_nan() || step <= 0.0 {
            return None;
        }
        let mut slot = 0.0;
        let mut slots = vec![0.0];
        for w in ts.windows(2) {
            slot += ((w[1] - w[0]) / step).round().max(1.0);
            slots.push(slot);
        }
        let n = ts.len() as f64;
        let (ms, mt) = (slots.iter().sum::<f64>() / n, ts.iter().sum::<f64>() / n);
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for (s, t) in slots.iter().zip(ts) {
            sxy += (s - ms) * (t - mt);
            sxx += (s - ms) * (s - ms);
        }
        let period_s = sxy / sxx;
        (period_s.is_finite() && period_s > 0.0).then(|| 1.0 / period_s)
    }

    /// The rates the stream gives, frames per second (`r_frame_rate`, `avg_frame_rate`),
    /// leaving out those it does not know (`0/0`).
    pub fn rates_fps(&self) -> Vec<f64> {
        [&self.r_frame_rate, &self.avg_frame_rate]
            .into_iter()
            .filter_map(|r| rational(r))
            .collect()
    }

    /// Checks the video against capture.json: the same frame size, and a nominal rate equal
    /// to `fps` within [`FPS_TOLERANCE`]. Per-frame timestamps are not checked: dropped
    /// frames and variable frame rate leave the nominal rate as it is.
    pub fn check(&self, path: &Path, meta: &CaptureMeta) -> Result<(), CaptureError> {
        if let Some(m) = size_mismatch((self.width_px, self.height_px), &meta.camera) {
            return Err(CaptureError::invalid(path, None, format!("the video {m}")));
        }
        let rates = self.rates_fps();
        // Either rate may be the nominal one: a variable-rate phone clip has a fine-grained
        // r_frame_rate (e.g. 90000/1) and its real rate in avg_frame_rate, while a clip with
        // dropped frames keeps the nominal rate in r_frame_rate only; and where both miss it
        // (a jittered clock with lost frames), the timestamps' own rate is it.
        let same = |r: f64| ((r - meta.fps) / r).abs() <= FPS_TOLERANCE;
        let nominal = rates.iter().copied().chain(self.timestamp_rate_fps());
        if !rates.is_empty() && !nominal.into_iter().any(same) {
            return Err(CaptureError::invalid(
                path,
                None,
                format!(
                    "the video runs at {} fps (r_frame_rate {}, avg_frame_rate {}{}) but capture.json fps = {}",
                    fmt_fps(self.timestamp_rate_fps().unwrap_or(rates[0])),
                    self.r_frame_rate,
                    self.avg_frame_rate,
                    self.timestamp_rate_fps()
                        .map(|r| format!(", timestamps {} fps", fmt_fps(r)))
                        .unwrap_or_default(),
                    meta.fps
                ),
            ));
        }
        if self.frame_count == Some(0) {
            return Err(CaptureError::invalid(
                path,
                None,
                "the video holds no frames",
            ));
        }
        Ok(())
    }
}

/// The packets' presentation timestamps in ffprobe's JSON, seconds, sorted into presentation
/// order (packets come in decoding order), less the packets the container discards (flag
/// `D`: an edit list's lead-in, which the decoder does not output); empty when the time base
/// is unknown or a packet has no timestamp.
fn packet_stamps_s(v: &serde_json::Value, time_base: &str) -> Vec<f64> {
    let (Some(packets), Some(tb)) = (
        v.get("packets").and_then(|p| p.as_array()),
        time_base_s(time_base),
    ) else {
        return Vec::new();
    };
    let mut ticks = Vec::with_capacity(packets.len());
    for p in packets {
        let flags = p.get("flags").and_then(|f| f.as_str()).unwrap_or("");
        if flags.contains('D') {
            continue;
        }
        match p.get("pts").and_then(|t| t.as_i64()) {
            Some(t) => ticks.push(t),
            None => return Vec::new(),
        }
    }
    ticks.sort_unstable();
    ticks.into_iter().map(|t| t as f64 * tb).collect()
}

/// `1/90000` -> 1.1e-5 s; `None` when malformed or not positive.
fn time_base_s(tb: &str) -> Option<f64> {
    let (n, d) = tb.split_once('/')?;
    let (n, d): (f64, f64) = (n.trim().parse().ok()?, d.trim().parse().ok()?);
    let q = n / d;
    (q.is_finite() && q > 0.0).then_some(q)
}

/// `30000/1001` -> 29.97; `None` for `0/0`, a zero or a malformed rate.
fn rational(r: &str) -> Option<f64> {
    let (n, d) = r.split_once('/').unwrap_or((r, "1"));
    let (n, d): (f64, f64) = (n.trim().parse().ok()?, d.trim().parse().ok()?);
    let q = n / d;
    (q.is_finite() && q > 0.0).then_some(q)
}

/// A rate to at most three decimals, without trailing zeros (29.97, 25).
fn fmt_fps(r: f64) -> String {
    let s = format!("{r:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Probes `video.mp4` with `ffprobe` (which ships with ffmpeg).
pub fn probe_video(path: &Path) -> Result<VideoProbe, CaptureError> {
    probe_video_with("ffprobe", path)
}

/// [`probe_video`] with the program named (tests name one that does not exist).
///
/// One run lists the stream and every packet's timestamp: the packets are read, not decoded
/// (a 500-frame 720p H.264 clip probes in about a tenth of a second), and their count is the
/// frame count of containers whose header has none (Matroska, MPEG-TS).
pub(crate) fn probe_video_with(program: &str, path: &Path) -> Result<VideoProbe, CaptureError> {
    let out = Command::new(program)
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=width,height,r_frame_rate,avg_frame_rate,nb_frames,time_base:stream_tags=rotate,creation_time:stream_side_data=rotation:format_tags=creation_time:packet=pts,flags",
            "-of",
            "json",
        ])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| {
            CaptureError::invalid(
                path,
                None,
                format!("cannot start `{program}` to check the video ({e}); install ffmpeg (it provides ffprobe) or provide frames/ as PNGs"),
            )
        })?;
    if !out.status.success() {
        let last = last_line(&String::from_utf8_lossy(&out.stderr), path);
        return Err(CaptureError::invalid(
            path,
            None,
            format!("{program} cannot read the video ({}): {last}", out.status),
        ));
    }
    VideoProbe::parse(&String::from_utf8_lossy(&out.stdout))
        .map_err(|m| CaptureError::invalid(path, None, m))
}
