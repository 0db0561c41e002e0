//! The Canny + Hough baseline of the paper's Table 3.
//!
//! Each frame: Canny edges of the whole frame, straight lines by the Hough transform
//! (`imageproc`), and the line nearest to the tracked one (on frame 0: nearest to the tap)
//! painted a few pixels wide across the image. It has no notion of sag, width or identity
//! beyond "nearest line", which is why it scores low on sagging, galloping, crossing
//! conductors; it is here to be compared against, not used.

use crate::{PointPrompt, SegmentError, SegmentOutput, Segmenter, SegmenterFactory};
use gallop_capture::Frame;
use image::GrayImage;
use imageproc::hough::{detect_lines, LineDetectionOptions, PolarLine};

/// Settings of the baseline.
#[derive(Debug, Clone, PartialEq)]
pub struct HoughConfig {
    /// Canny low threshold (8-bit gradient units).
    pub canny_low: f32,
    /// Canny high threshold.
    pub canny_high: f32,
    /// Votes needed, as a fraction of the image width.
    pub vote_fraction: f32,
    /// Non-maximum suppression radius in the accumulator.
    pub suppression_radius: u32,
    /// Largest jump of the tracked line between frames, px (at the tap's column).
    pub max_jump_px: f64,
    /// Largest turn between frames, degrees.
    pub max_turn_deg: u32,
    /// Painted mask width, px.
    pub mask_width_px: f64,
}

impl Default for HoughConfig {
    fn default() -> Self {
        HoughConfig {
            canny_low: 10.0,
            canny_high: 30.0,
            vote_fraction: 0.2,
            suppression_radius: 6,
            max_jump_px: 30.0,
            max_turn_deg: 5,
            mask_width_px: 3.0,
        }
    }
}

/// Makes [`HoughSegmenter`]s.
#[derive(Debug, Clone, Default)]
pub struct HoughFactory {
    /// Settings given to every instance.
    pub config: HoughConfig,
}

impl SegmenterFactory for HoughFactory {
    fn name(&self) -> &'static str {
        "canny-hough"
    }

    fn create(&self, _object_id: usize) -> Result<Box<dyn Segmenter>, SegmentError> {
        Ok(Box::new(HoughSegmenter::new(self.config.clone())))
    }
}

/// The Canny + Hough baseline for one conductor.
#[derive(Debug, Clone)]
pub struct HoughSegmenter {
    cfg: HoughConfig,
    size: Option<(u32, u32)>,
    anchor_u: f64,
    line: Option<PolarLine>,
}

impl HoughSegmenter {
    /// A fresh instance.
    pub fn new(cfg: HoughConfig) -> Self {
        HoughSegmenter {
            cfg,
            size: None,
            anchor_u: 0.0,
            line: None,
        }
    }

    fn lines(&self, frame: &Frame) -> Vec<PolarLine> {
        let luma = frame.luma();
        let gray = GrayImage::from_fn(luma.width(), luma.height(), |u, v| {
            image::Luma([(luma.get_pixel(u, v).0[0].clamp(0.0, 1.0) * 255.0).round() as u8])
        });
        let edges = imageproc::edges::canny(&gray, self.cfg.canny_low, self.cfg.canny_high);
        let opts = LineDetectionOptions {
            vote_threshold: (self.cfg.vote_fraction * luma.width() as f32) as u32,
            suppression_radius: self.cfg.suppression_radius,
        };
        // Conductors run across the frame: keep lines within 45 deg of horizontal.
        detect_lines(&edges, opts)
            .into_iter()
            .filter(|l| (45..=135).contains(&l.angle_in_degrees))
            .collect()
    }

    fn output(&self, w: u32, h: u32, line: &PolarLine) -> SegmentOutput {
        let mut mask = GrayImage::new(w, h);
        let half = 0.5 * self.cfg.mask_width_px;
        for u in 0..w {
            let c = v_at(line, u as f64);
            let lo = (c - half).ceil().max(0.0) as i64;
            let hi = ((c + half).floor() as i64).min(h as i64 - 1);
            for v in lo..=hi {
                mask.put_pixel(u, v as u32, image::Luma([255]));
            }
        }
        SegmentOutput {
            mask,
            confidence: 0.5,
            present: true,
        }
    }
}

/// Row of a (non-vertical) polar line at column `u`: `u cos m + v sin m = r`.
fn v_at(l: &PolarLine, u: f64) -> f64 {
    let m = (l.angle_in_degrees as f64).to_radians();
    (l.r as f64 - u * m.cos()) / m.sin()
}

impl Segmenter for HoughSegmenter {
    fn name(&self) -> &'static str {
        "canny-hough"
    }

    fn init(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<SegmentOutput, SegmentError> {
        let Some(p) = prompts.iter().find(|p| p.positive) else {
            return Err(SegmentError::NoPositivePrompt { conductor: None });
        };
        self.size = Some((frame.width(), frame.height()));
        self.anchor_u = p.u_px;
        let best = self.lines(frame).into_iter().min_by(|a, b| {
            let da = (v_at(a, p.u_px) - p.v_px).abs();
            let db = (v_at(b, p.u_px) - p.v_px).abs();
            da.total_cmp(&db)
        });
        self.line = best;
        Ok(match &self.line {
            Some(l) => self.output(frame.width(), frame.height(), l),
            None => SegmentOutput::absent(frame.width(), frame.height()),
        })
    }

    fn correct(
        &mut self,
        frame: &Frame,
        prompts: &[PointPrompt],
    ) -> Result<SegmentOutput, SegmentError> {
        self.init(frame, prompts)
    }

    fn track(&mut self, frame: &Frame) -> Result<SegmentOutput, SegmentError> {
        crate::check_frame_size(self.size, frame)?;
        let (w, h) = (frame.width(), frame.height());
        let Some(prev) = self.line else {
            return Ok(SegmentOutput::absent(w, h));
        };
        let v_prev = v_at(&prev, self.anchor_u);
        let best = self
            .lines(frame)
            .into_iter()
            .filter(|l| l.angle_in_degrees.abs_diff(prev.angle_in_degrees) <= self.cfg.max_turn_deg)
            .map(|l| ((v_at(&l, self.anchor_u) - v_prev).abs(), l))
            .filter(|(d, _)| *d <= self.cfg.max_jump_px)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        Ok(match best {
            Some((_, l)) => {
                self.line = Some(l);
                self.output(w, h, &l)
            }
            None => SegmentOutput::absent(w, h),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gallop_imgproc::synth::{draw_scene, frame_from_luma, Line};

    #[test]
    fn finds_a_straight_line_and_misses_the_sag() {
        let straight = Line::straight(0.05, 60.0, 2.0);
        let img = draw_scene(400, 200, &[straight], 0.005, 0.8, 1);
        let f = frame_from_luma(0, 0.0, &img);
        let mut s = HoughSegmenter::new(HoughConfig::default());
        let p = PointPrompt {
            u_px: 200.0,
            v_px: straight.v_at(200.0),
            positive: true,
        };
        let out = s.init(&f, &[p]).unwrap();
        assert!(out.present);
        let l = s.line.unwrap();
        for u in [0.0, 200.0, 399.0] {
            assert!((v_at(&l, u) - straight.v_at(u)).abs() < 3.0, "at {u}");
        }
        // A sagging conductor: the best straight line is far off somewhere.
        let mut sag = Line::straight(0.0, 60.0, 2.0);
        sag.poly = [60.0, 0.3, -0.3 / 400.0];
        let img = draw_scene(400, 200, &[sag], 0.005, 0.8, 2);
        let f = frame_from_luma(1, 0.1, &img);
        let out = s.track(&f).unwrap();
        if out.present {
            let l = s.line.unwrap();
            let worst = (0..400)
                .map(|u| (v_at(&l, u as f64) - sag.v_at(u as f64)).abs())
                .fold(0.0, f64::max);
            assert!(
                worst > 5.0,
                "a straight line cannot follow a 30 px sag ({worst})"
            );
        }
    }
}
