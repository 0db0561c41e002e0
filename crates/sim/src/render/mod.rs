//! Rendering frames that are hard in the ways the field is hard, and their label masks.
//!
//! Per clip, [`StaticLayers`] precomputes what does not move: the sky with clouds and a ridge
//! ([`sky`]), bare trees and the lattice towers ([`clutter`]), all for the gimbal's view with a
//! margin, plus the snowflakes' constants and the occluders' places. Per frame:
//!
//! 1. the static layer is sampled through the homography `K R^T K_t^-1` of the camera's turn
//!    since the first frame (tripod shake, gimbal drift: a pure rotation moves every depth
//!    alike) and of focus breathing's change of scale (`K_t`), or copied when nothing moved;
//!    with a rolling shutter each row through the turn at its own exposure time; out of focus,
//!    the warped layer is blurred by the defocus (a Gaussian over the whole frame);
//! 2. the conductors are projected with the true camera and drawn with their physical width
//!    through the optical line profile ([`canvas`], [`conductors`]), far ones first, fogged by
//!    distance, each point where its row saw it under a rolling shutter;
//! 3. occluders ([`occluders`]) and falling snow and rain in front of everything
//!    ([`weather`]);
//! 4. vignetting, low-sun glare (added light), exposure with its auto-exposure and
//!    white-balance changes, auto-gain, read and photon noise, 8-bit quantisation ([`noise`]).
//!
//! Steps 1-4 run fused in horizontal bands of rows in parallel (rayon). Every random number
//! of a pixel comes from a stateless stream keyed by (seed, frame, row), so the bytes do not
//! depend on the thread count or order. The label mask follows the rule in [`conductors`].

pub mod canvas;
pub mod clutter;
pub mod conductors;
pub mod far_line;
pub mod fittings;
pub mod noise;
pub mod occluders;
pub mod sky;
pub mod weather;

use crate::rng::RowNoise;
use crate::Simulation;
use canvas::{total_blur_px, Coverage};
use image::{GrayImage, RgbImage};
use nalgebra::Matrix3;
use rayon::prelude::*;

/// Linear RGB in 0..1.
pub type Rgb = [f32; 3];

/// Blends `c` over `px` with opacity `a`.
#[inline]
pub fn blend(px: &mut Rgb, c: Rgb, a: f32) {
    px[0] += (c[0] - px[0]) * a;
    px[1] += (c[1] - px[1]) * a;
    px[2] += (c[2] - px[2]) * a;
}

/// Rows per parallel band (small enough that a band's buffers stay in cache).
const BAND_ROWS: usize = 16;

/// Pixels per run of the shake warp that share one shift.
const WARP_RUN: usize = 64;

/// Exposure time as a fraction of the frame interval (motion blur of snow).
const SHUTTER_FRACTION: f64 = 0.5;

/// What is computed once per clip.
#[derive(Debug)]
pub struct StaticLayers {
    margin: usize,
    /// Width of `bg`, including the margins.
    stride: usize,
    /// Sky, ridge, trees and towers for the gimbal's view, `(W + 2M) x (H + 2M)`; four lanes
    /// per pixel (the fourth unused) so the shake warp's bilinear taps are one SIMD load each.
    bg: Vec<[f32; 4]>,
    /// Stations at which each conductor's polyline is drawn.
    pub draw_stations: Vec<Vec<f64>>,
    occluders: Vec<occluders::Sprite>,
    flakes: Vec<weather::Flake>,
    drops: Vec<weather::Drop>,
    blur_px: f32,
    /// Radiance added by low-sun glare at each pixel, when there is glare.
    glare: Option<Vec<Rgb>>,
    /// Warp every pixel through the exact homography (focus breathing scales the image and a
    /// drifting gimbal turns it by up to degrees: a 64-pixel run is not one shift then).
    precise_warp: bool,
    /// The column part of the vignetting, `(u - cx)^2 / (cx^2 + cy^2)`.
    column_vignetting: Vec<f32>,
}

impl StaticLayers {
    /// Precomputes the static layers of a simulation.
    pub fn new(sim: &Simulation) -> Self {
        let scene = sim.scene();
        let k = *sim.intrinsics();
        let pose = sim.gimbal_pose();
        let (w, h) = (k.width as usize, k.height as usize);
        // Room for 4 sigma of shake plus the blur, so the warp never samples outside.
        let shake_px = 4.0 * scene.shake.rms_deg.to_radians() * k.fx.max(k.fy) * 1.3;
        let drift = &scene.camera.drift;
        let drift_px =
            drift.pan_deg.abs().max(drift.tilt_deg.abs()).to_radians() * k.fx.max(k.fy) * 1.1;
        let breathing_px = scene.camera.focus.magnification.abs() * k.cx.hypot(k.cy);
        let margin = ((shake_px + drift_px + breathing_px).ceil() as usize + 4).min(96);
        let stride = w + 2 * margin;
        let rows = h + 2 * margin;
        let px_angle = (1.0 / k.fx) as f32;
        let mut bg = vec![[0.0f32; 3]; stride * rows];
        bg.par_chunks_mut(stride).enumerate().for_each(|(y, row)| {
            for (x, cell) in row.iter_mut().enumerate() {
                let d = sky::pixel_direction(
                    &k,
                    &pose,
                    x as f32 - margin as f32,
                    y as f32 - margin as f32,
                );
                *cell = sky::sky_colour(scene, &d, px_angle);
            }
        });
        let blur_px = total_blur_px(scene.look.psf_sigma_px);
        let horizon = scene.look.sky_horizon_rgb.map(|v| v as f32);
        let mut composite = |cov: &Coverage, rgb: Rgb| {
            for (cell, a) in bg.iter_mut().zip(&cov.data) {
                if *a > 0.0 {
                    blend(cell, rgb, *a);
                }
            }
        };
        let fogged = |rgb: Rgb, d_m: f64| {
            let f = weather::fog_fraction(scene, d_m);
            [
                rgb[0] + (horizon[0] - rgb[0]) * f,
                rgb[1] + (horizon[1] - rgb[1]) * f,
                rgb[2] + (horizon[2] - rgb[2]) * f,
            ]
        };
        if scene.clutter.far_line.is_some() {
            let mut cov = Coverage::new(stride, rows);
            if let Some(d) = far_line::draw(sim, &mut cov, margin as f32, blur_px) {
                let rgb = scene.look.conductor_rgb.map(|v| v as f32);
                composite(&cov, fogged(rgb, d));
            }
        }
        if scene.clutter.trees > 0 {
            let mut cov = Coverage::new(stride, rows);
            let mut snow = (scene.clutter.tree_snow > 0.0).then(|| Coverage::new(stride, rows));
            clutter::draw_trees(sim, &mut cov, snow.as_mut(), margin as f32, blur_px);
            // Trees stand beyond the corridor, a couple of hundred metres away.
            composite(&cov, fogged([0.20, 0.18, 0.17], 250.0));
            if let Some(snow) = &snow {
                composite(snow, fogged(weather::FLAKE_RGB, 250.0));
            }
        }
        if scene.clutter.towers {
            let mut cov = Coverage::new(stride, rows);
            if let Some(d) = clutter::draw_towers(sim, &mut cov, margin as f32, blur_px) {
                composite(&cov, fogged([0.30, 0.31, 0.32], d));
            }
        }
        StaticLayers {
            margin,
            stride,
            bg: bg.iter().map(|c| [c[0], c[1], c[2], 0.0]).collect(),
            draw_stations: (0..sim.conductor_count())
                .map(|c| conductors::draw_stations(sim, c))
                .collect(),
            occluders: occluders::layouts(sim)
                .iter()
                .map(|o| occluders::Sprite::new(o, scene.seed))
                .collect(),
            flakes: weather::flakes(scene),
            drops: weather::drops(scene),
            blur_px,
            glare: scene.look.glare.is_on().then(|| glare_layer(scene)),
            precise_warp: scene.camera.focus.is_on() || scene.camera.drift.is_on(),
            column_vignetting: {
                let (cx, cy) = (k.cx as f32, k.cy as f32);
                (0..w)
                    .map(|u| (u as f32 - cx).powi(2) / (cx * cx + cy * cy))
                    .collect()
            },
        }
    }

    /// The static layer at the gimbal-view point `(u, v)`, bilinear.
    #[inline]
    fn sample_point(&self, u: f32, v: f32) -> Rgb {
        let m = self.margin as f32;
        let rows = self.bg.len() / self.stride;
        let x = (u + m).clamp(0.0, (self.stride - 2) as f32);
        let y = (v + m).clamp(0.0, (rows - 2) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let i = y0 * self.stride + x0;
        let (a, b) = (self.bg[i], self.bg[i + 1]);
        let (c, d) = (self.bg[i + self.stride], self.bg[i + self.stride + 1]);
        let (w00, w01) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy));
        let (w10, w11) = ((1.0 - fx) * fy, fx * fy);
        [
            a[0] * w00 + b[0] * w01 + c[0] * w10 + d[0] * w11,
            a[1] * w00 + b[1] * w01 + c[1] * w10 + d[1] * w11,
            a[2] * w00 + b[2] * w01 + c[2] * w10 + d[2] * w11,
        ]
    }

    /// Appends `n` pixels of the static layer sampled at gimbal-view points `(u + k, v)`,
    /// k = 0..n: one bilinear weight set for the whole run.
    #[inline]
    fn sample_run(&self, u: f32, v: f32, n: usize, out: &mut Vec<Rgb>) {
        let m = self.margin as f32;
        let rows = self.bg.len() / self.stride;
        let x = (u + m).clamp(0.0, (self.stride - n - 1) as f32);
        let y = (v + m).clamp(0.0, (rows - 2) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let (w00, w01) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy));
        let (w10, w11) = ((1.0 - fx) * fy, fx * fy);
        let i = y0 * self.stride + x0;
        let top = &self.bg[i..i + n + 1];
        let bottom = &self.bg[i + self.stride..i + self.stride + n + 1];
        out.extend((0..n).map(|k| {
            let (a, b, c, d) = (top[k], top[k + 1], bottom[k], bottom[k + 1]);
            [
                a[0] * w00 + b[0] * w01 + c[0] * w10 + d[0] * w11,
                a[1] * w00 + b[1] * w01 + c[1] * w10 + d[1] * w11,
                a[2] * w00 + b[2] * w01 + c[2] * w10 + d[2] * w11,
            ]
        }));
    }
}

/// The glare's added radiance at every pixel (see [`crate::scene::GlareSpec`]).
fn glare_layer(scene: &crate::scene::Scene) -> Vec<Rgb> {
    let g = &scene.look.glare;
    let (w, h) = (
        scene.camera.width_px as usize,
        scene.camera.height_px as usize,
    );
    let (cu, cv) = (g.centre[0] * w as f64, g.centre[1] * h as f64);
    let r_px = g.radius * w as f64;
    let mut out = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            let d2 = ((x as f64 - cu).powi(2) + (y as f64 - cv).powi(2)) / (r_px * r_px);
            let add = g.bloom * (-0.5 * d2).exp() + g.veil / (1.0 + d2 / 9.0);
            out.push(g.rgb.map(|c| (c * add) as f32));
        }
    }
    out
}

/// The homography from `cam`'s pixels back to the first frame's gimbal view, where the static
/// layer was drawn: `K R^T K_t^-1` for the camera's turn R since then and its intrinsics
/// `K_t` now (focus breathing); `None` when the camera is the gimbal's first view.
fn warp_for(sim: &Simulation, cam: &gallop_camera::Camera) -> Option<Matrix3<f32>> {
    let k = sim.intrinsics();
    (cam.pose != sim.gimbal_pose() || cam.intrinsics != *k).then(|| {
        let r = cam.pose.world_to_camera * sim.gimbal_pose().world_to_camera.inverse();
        let kk = Matrix3::new(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
        let kt = &cam.intrinsics;
        let kinv = Matrix3::new(kt.fx, 0.0, kt.cx, 0.0, kt.fy, kt.cy, 0.0, 0.0, 1.0)
            .try_inverse()
            .expect("focal lengths are positive");
        (kk * r.inverse().matrix() * kinv).cast::<f32>()
    })
}

/// Everything one frame's bands need, computed once per frame.
struct FrameJob<'a> {
    layers: &'a StaticLayers,
    lines: Vec<conductors::LineDraw>,
    flakes: Vec<weather::FlakeDraw>,
    occluders: Vec<(&'a occluders::Sprite, i64)>,
    /// Camera pixel -> gimbal-view pixel homography, when the camera moved.
    warp: Option<Matrix3<f32>>,
    /// Under a rolling shutter, the homography of each row (at its exposure time).
    row_warps: Option<Vec<Option<Matrix3<f32>>>>,
    /// The whole frame's background, already warped and blurred (when out of focus).
    defocused_bg: Option<Vec<Rgb>>,
    /// Total blur of the lines (PSF, pixel and defocus), px.
    blur_px: f32,
    /// Exposure factor times white balance, per channel, when the scene changes them.
    exposure_rgb: Option<[f32; 3]>,
    sensor: noise::SensorModel,
    vignetting: f32,
    seed: u64,
    frame: usize,
    width: usize,
    centre: [f32; 2],
    inv_r2: f32,
}

/// Renders one frame (see the module doc).
pub fn render_frame(
    sim: &Simulation,
    layers: &StaticLayers,
    frame: usize,
    rgb: &mut RgbImage,
    labels: Option<&mut GrayImage>,
) {
    let scene = sim.scene();
    let k = *sim.intrinsics();
    if rgb.dimensions() != (k.width, k.height) {
        *rgb = RgbImage::new(k.width, k.height);
    }
    let t_s = sim.time_s(frame);
    let cam = sim.camera_at(frame);
    // A pure rotation R of the camera maps pixels by K R^T K^-1.
    let warp = warp_for(sim, &cam);
    let row_warps = (sim.readout_s() > 0.0).then(|| {
        (0..k.height)
            .map(|v| warp_for(sim, &sim.camera_at_time(sim.row_time_s(t_s, v as f64))))
            .collect()
    });
    let defocus_px = sim.defocus_px(t_s);
    let blur_px = if defocus_px > 0.0 {
        let psf = scene.look.psf_sigma_px;
        total_blur_px((psf * psf + defocus_px * defocus_px).sqrt())
    } else {
        layers.blur_px
    };
    let exposure_s = SHUTTER_FRACTION / scene.fps;
    let mut flakes = weather::flake_draws(scene, &layers.flakes, t_s, exposure_s);
    flakes.extend(weather::rain_draws(scene, &layers.drops, t_s, exposure_s));
    let (cx, cy) = (k.cx as f32, k.cy as f32);
    let mut job = FrameJob {
        layers,
        lines: conductors::lines(sim, layers, &cam, t_s),
        flakes,
        occluders: layers
            .occluders
            .iter()
            .filter_map(|o| o.offset_px(t_s).map(|off| (o, off)))
            .collect(),
        warp,
        row_warps,
        defocused_bg: None,
        blur_px,
        exposure_rgb: (!scene.look.exposure_changes.is_empty()).then(|| {
            crate::scene::exposure_factors_at(&scene.look.exposure_changes, t_s).map(|v| v as f32)
        }),
        sensor: noise::SensorModel::new(
            scene.look.exposure,
            scene.look.read_noise,
            scene.look.shot_noise,
        ),
        vignetting: scene.look.vignetting as f32,
        seed: scene.seed,
        frame,
        width: k.width as usize,
        centre: [cx, cy],
        inv_r2: 1.0 / (cx * cx + cy * cy),
    };
    let w = job.width;
    if defocus_px > 0.0 {
        job.defocused_bg = Some(defocused_background(&job, k.height as usize, defocus_px));
    }
    let out: &mut [u8] = rgb.as_mut();
    out.par_chunks_mut(BAND_ROWS * w * 3)
        .enumerate()
        .for_each(|(band, out)| job.band(band * BAND_ROWS, out));
    if let Some(labels) = labels {
        if labels.dimensions() != (k.width, k.height) {
            *labels = GrayImage::new(k.width, k.height);
        }
        conductors::labels(&job.lines, &job.occluders, labels);
    }
}

/// The frame's whole background, warped, then blurred by the defocus (the `image` crate's
/// Gaussian): a lens out of focus blurs the sky and the trees as it does the lines.
fn defocused_background(job: &FrameJob, height: usize, defocus_px: f64) -> Vec<Rgb> {
    let w = job.width;
    let mut warped = Vec::with_capacity(w * height);
    job.background(0, height, &mut warped);
    let flat: Vec<f32> = warped.iter().flatten().copied().collect();
    let img = image::Rgb32FImage::from_raw(w as u32, height as u32, flat)
        .expect("the buffer holds the frame");
    let blurred = image::imageops::blur(&img, defocus_px as f32);
    blurred
        .as_raw()
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .collect()
}

impl FrameJob<'_> {
    /// Renders the rows `y0 ..` that `out` holds (RGB8).
    fn band(&self, y0: usize, out: &mut [u8]) {
        let w = self.width;
        let rows = out.len() / (w * 3);
        let mut buf: Vec<Rgb> = Vec::with_capacity(w * rows);
        match &self.defocused_bg {
            Some(bg) => buf.extend_from_slice(&bg[y0 * w..(y0 + rows) * w]),
            None => self.background(y0, rows, &mut buf),
        }
        self.conductors(y0, rows, &mut buf);
        self.occluders(y0, rows, &mut buf);
        self.snow(y0, rows, &mut buf);
        self.sensor(y0, rows, &buf, out);
    }

    /// 1. The static layer, through the shake warp.
    #[inline(never)]
    fn background(&self, y0: usize, rows: usize, buf: &mut Vec<Rgb>) {
        let (w, layers) = (self.width, self.layers);
        for y in y0..y0 + rows {
            let warp = match &self.row_warps {
                Some(rows) => &rows[y],
                None => &self.warp,
            };
            match warp {
                None => {
                    let start = (y + layers.margin) * layers.stride + layers.margin;
                    buf.extend(
                        layers.bg[start..start + w]
                            .iter()
                            .map(|c| [c[0], c[1], c[2]]),
                    );
                }
                Some(hm) if layers.precise_warp => {
                    let yf = y as f32;
                    buf.extend((0..w).map(|x| {
                        let xf = x as f32;
                        let z = hm[(2, 0)] * xf + hm[(2, 1)] * yf + hm[(2, 2)];
                        let su = (hm[(0, 0)] * xf + hm[(0, 1)] * yf + hm[(0, 2)]) / z;
                        let sv = (hm[(1, 0)] * xf + hm[(1, 1)] * yf + hm[(1, 2)]) / z;
                        layers.sample_point(su, sv)
                    }));
                }
                Some(hm) => {
                    // A shake of a fraction of a degree maps a run of 64 pixels to a run of
                    // 64 source pixels shifted by a constant to within 0.01 px: per run, one
                    // mapped point gives the shift, then a constant-weight bilinear streams
                    // over contiguous memory.
                    let yf = y as f32;
                    let mut x0 = 0;
                    while x0 < w {
                        let n = WARP_RUN.min(w - x0);
                        let xc = x0 as f32 + 0.5 * (n - 1) as f32;
                        let z = hm[(2, 0)] * xc + hm[(2, 1)] * yf + hm[(2, 2)];
                        let su = (hm[(0, 0)] * xc + hm[(0, 1)] * yf + hm[(0, 2)]) / z;
                        let sv = (hm[(1, 0)] * xc + hm[(1, 1)] * yf + hm[(1, 2)]) / z;
                        layers.sample_run(x0 as f32 + (su - xc), sv, n, buf);
                        x0 += n;
                    }
                }
            }
        }
    }

    /// 2. The conductors, far first.
    #[inline(never)]
    fn conductors(&self, y0: usize, rows: usize, buf: &mut [Rgb]) {
        let w = self.width;
        let mut cov = vec![0.0f32; w * rows];
        let mut tint = vec![0.0f32; w * rows];
        let mut touched = vec![(usize::MAX, 0usize); rows];
        for line in &self.lines {
            conductors::raster_band(
                line,
                self.blur_px,
                &mut cov,
                &mut tint,
                w,
                y0,
                rows,
                &mut touched,
            );
            for (r, t) in touched.iter_mut().enumerate() {
                if t.0 == usize::MAX {
                    continue;
                }
                for x in t.0..=t.1 {
                    let i = r * w + x;
                    let a = cov[i];
                    if a > 0.0 {
                        let rgb = if line.tints.is_empty() {
                            line.rgb
                        } else {
                            let f = tint[i];
                            let (p, q) = (line.rgb, line.rgb_end);
                            [
                                p[0] + (q[0] - p[0]) * f,
                                p[1] + (q[1] - p[1]) * f,
                                p[2] + (q[2] - p[2]) * f,
                            ]
                        };
                        blend(&mut buf[i], rgb, a);
                        cov[i] = 0.0;
                    }
                }
                *t = (usize::MAX, 0);
            }
        }
    }

    /// 3a. Occluders in front of the conductors.
    #[inline(never)]
    fn occluders(&self, y0: usize, rows: usize, buf: &mut [Rgb]) {
        let w = self.width;
        for &(o, off) in &self.occluders {
            let ya = (o.v0 + off).max(y0 as i64);
            let yb = (o.v0 + off + o.height as i64 - 1).min((y0 + rows) as i64 - 1);
            let xa = o.u0.max(0);
            let xb = (o.u0 + o.width as i64 - 1).min(w as i64 - 1);
            for y in ya..=yb {
                for x in xa..=xb {
                    let a = o.alpha_at(x, y, off);
                    if a > 0.0 {
                        let c = o.rgb_at(x, y, off);
                        let px = &mut buf[(y as usize - y0) * w + x as usize];
                        blend(px, c, a);
                    }
                }
            }
        }
    }

    /// 3b. Falling snow in front of everything.
    #[inline(never)]
    fn snow(&self, y0: usize, rows: usize, buf: &mut [Rgb]) {
        let w = self.width;
        let (band_top, band_bottom) = (y0 as f32, (y0 + rows) as f32 - 1.0);
        for f in &self.flakes {
            let (top, bottom) = f.rows();
            if bottom < band_top || top > band_bottom {
                continue;
            }
            let reach = 3.0 * f.sigma_px + 1.0;
            let xa = (f.a[0].min(f.b[0]) - reach).max(0.0).ceil() as usize;
            let xb = (f.a[0].max(f.b[0]) + reach).min(w as f32 - 1.0);
            if xb < xa as f32 {
                continue;
            }
            let ya = top.max(band_top).ceil() as usize;
            let yb = bottom.min(band_bottom) as usize;
            let k2 = -0.5 / (f.sigma_px * f.sigma_px);
            let cut2 = reach * reach;
            for y in ya..=yb {
                let row = &mut buf[(y - y0) * w..(y - y0 + 1) * w];
                for (x, px) in row.iter_mut().enumerate().take(xb as usize + 1).skip(xa) {
                    let d2 = canvas::segment_distance2([x as f32, y as f32], f.a, f.b);
                    if d2 > cut2 {
                        continue;
                    }
                    let a = f.opacity * (d2 * k2).exp();
                    blend(px, f.rgb, a);
                }
            }
        }
    }

    /// 4. Vignetting, exposure, gain, noise, quantisation.
    #[inline(never)]
    fn sensor(&self, y0: usize, rows: usize, buf: &[Rgb], out: &mut [u8]) {
        let w = self.width;
        let [_, cy] = self.centre;
        let mut noise: Vec<f32> = Vec::with_capacity(w);
        for r in 0..rows {
            let y = y0 + r;
            let mut rng = RowNoise::new(self.seed, self.frame, y);
            noise.clear();
            noise.extend((0..w).map(|_| rng.normal()));
            let dy = y as f32 - cy;
            let row_vig = 1.0 - self.vignetting * dy * dy * self.inv_r2;
            let row_out = &mut out[r * w * 3..(r + 1) * w * 3];
            let glare = self.layers.glare.as_ref().map(|g| &g[y * w..(y + 1) * w]);
            for (x, (((px, o), n), cv)) in buf[r * w..(r + 1) * w]
                .iter()
                .zip(row_out.chunks_exact_mut(3))
                .zip(&noise)
                .zip(&self.layers.column_vignetting)
                .enumerate()
            {
                let vig = row_vig - self.vignetting * cv;
                let mut rad = [px[0] * vig, px[1] * vig, px[2] * vig];
                if let Some(g) = glare {
                    // Scattered in the lens: added after the vignetting.
                    let g = g[x];
                    rad = [rad[0] + g[0], rad[1] + g[1], rad[2] + g[2]];
                }
                if let Some(e) = self.exposure_rgb {
                    rad = [rad[0] * e[0], rad[1] * e[1], rad[2] * e[2]];
                }
                let [cr, cg, cb] = self.sensor.respond_rgb(rad, *n);
                // `as u8` saturates (and maps NaN to 0): no clamp needed.
                o[0] = (cr * 255.0 + 0.5) as u8;
                o[1] = (cg * 255.0 + 0.5) as u8;
                o[2] = (cb * 255.0 + 0.5) as u8;
            }
        }
    }
}
