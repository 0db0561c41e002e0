//! The static checks of a scene: every single value for range and finiteness, section by
//! section, the first failure naming the parameter by its dotted path.

use super::Scene;
use crate::SimError;

impl Scene {
    /// Checks every single value for range and finiteness, naming the first bad parameter.
    /// Geometric checks (camera placement, visibility) are done by `Simulation::new`.
    pub fn validate(&self) -> Result<(), SimError> {
        let mut c = Checker::default();
        check_clip(self, &mut c);
        check_conductors(self, &mut c);
        check_gallop(self, &mut c);
        check_camera(self, &mut c);
        check_sensors(self, &mut c);
        check_look(self, &mut c);
        check_weather(self, &mut c);
        check_occluders(self, &mut c);
        check_recording(self, &mut c);
        c.finish()
    }
}

/// The clip and the span: frame rate, frame count, span length and ground, and at least one
/// conductor.
fn check_clip(scene: &Scene, c: &mut Checker) {
    c.positive("fps", scene.fps);
    if scene.frames == 0 {
        c.fail("frames", 0, "a clip needs at least one frame");
    }
    c.positive("span.length_m", scene.span.length_m);
    c.finite("span.ground_z_m", scene.span.ground_z_m);
    if scene.conductors.is_empty() {
        c.fail("conductors", "[]", "a scene needs at least one conductor");
    }
}

/// Each conductor's attachments, sag, diameter, ice, bundle and galloping share.
fn check_conductors(scene: &Scene, c: &mut Checker) {
    for (i, k) in scene.conductors.iter().enumerate() {
        let p = |f: &str| format!("conductors.{i}.{f}");
        c.finite(&p("a_y_m"), k.a_y_m);
        c.finite(&p("a_z_m"), k.a_z_m);
        c.finite(&p("b_y_m"), k.b_y_m);
        c.finite(&p("b_z_m"), k.b_z_m);
        c.positive(&p("sag_m"), k.sag_m);
        if k.sag_m.is_finite() && k.sag_m >= 0.25 * scene.span.length_m {
            c.fail(
                &p("sag_m"),
                k.sag_m,
                format!(
                    "must be less than a quarter of the span ({} m)",
                    0.25 * scene.span.length_m
                ),
            );
        }
        c.positive(&p("diameter_m"), k.diameter_m);
        c.non_negative(&p("ice_thickness_m"), k.ice_thickness_m);
        if ![1, 2, 4].contains(&k.bundle_count) {
            c.fail(&p("bundle_count"), k.bundle_count, "must be 1, 2 or 4");
        }
        c.range(&p("bundle_spacing_m"), k.bundle_spacing_m, 0.1, 1.0);
        c.non_negative(&p("amplitude_scale"), k.amplitude_scale);
        c.finite(&p("phase_lag_deg"), k.phase_lag_deg);
        for (name, rgb) in [("rgb", k.rgb), ("rgb_b", k.rgb_b)] {
            for (j, v) in rgb.iter().flatten().enumerate() {
                c.range(&p(&format!("{name}.{j}")), *v, 0.0, 1.0);
            }
        }
        if let Some([a, b]) = k.rgb_ramp_x_m {
            c.range(&p("rgb_ramp_x_m.0"), a, 0.0, scene.span.length_m);
            c.range(&p("rgb_ramp_x_m.1"), b, a, scene.span.length_m);
        }
        for (f, fit) in k.fittings.iter().enumerate() {
            let q = |g: &str| p(&format!("fittings.{f}.{g}"));
            c.range(&q("station_x_m"), fit.station_x_m, 0.0, scene.span.length_m);
            c.range(&q("size_m"), fit.size_m, 0.0, 20.0);
            for (j, v) in fit.rgb.iter().flatten().enumerate() {
                c.range(&q(&format!("rgb.{j}")), *v, 0.0, 1.0);
            }
            if fit.kind == super::FittingKind::SpacerDamper && k.bundle_count < 2 {
                c.fail(
                    &q("kind"),
                    "spacer_damper",
                    "a spacer damper joins the sub-conductors of a bundle: needs bundle_count 2 or 4",
                );
            }
        }
    }
}

/// The galloping motion: amplitude, frequency, modes and trajectory; then, when every check so
/// far holds, that the frequency stays positive and below Nyquist and the amplitude above zero
/// over the clip.
fn check_gallop(scene: &Scene, c: &mut Checker) {
    let g = &scene.gallop;
    c.non_negative("gallop.amplitude_m", g.amplitude_m);
    c.positive("gallop.frequency_hz", g.frequency_hz);
    if g.modes.is_empty() || g.modes.len() > 3 {
        c.fail(
            "gallop.modes",
            format!("{} modes", g.modes.len()),
            "give 1 to 3 modes",
        );
    }
    for (m, mode) in g.modes.iter().enumerate() {
        if !(1..=3).contains(&mode.loops) {
            c.fail(
                &format!("gallop.modes.{m}.loops"),
                mode.loops,
                "must be 1, 2 or 3",
            );
        }
        if !(1..=3).contains(&mode.harmonic) {
            c.fail(
                &format!("gallop.modes.{m}.harmonic"),
                mode.harmonic,
                "must be 1, 2 or 3",
            );
        }
        c.non_negative(&format!("gallop.modes.{m}.weight"), mode.weight);
        c.finite(&format!("gallop.modes.{m}.phase_deg"), mode.phase_deg);
    }
    if g.amplitude_m > 0.0 && g.modes.iter().all(|m| m.weight == 0.0) {
        c.fail(
            "gallop.modes",
            "all weights 0",
            "at least one mode needs a weight > 0 for a non-zero amplitude",
        );
    }
    c.range("gallop.axis_ratio", g.axis_ratio, 0.0, 1.0);
    c.range("gallop.tilt_deg", g.tilt_deg, -90.0, 90.0);
    c.finite("gallop.drift_hz_per_s", g.drift_hz_per_s);
    c.finite("gallop.growth_per_s", g.growth_per_s);
    let duration_s = scene.frames.saturating_sub(1) as f64 / scene.fps;
    if c.ok() {
        let end_hz = g.frequency_hz + g.drift_hz_per_s * duration_s;
        if end_hz <= 0.0 {
            c.fail(
                "gallop.drift_hz_per_s",
                g.drift_hz_per_s,
                format!("the frequency would fall to {end_hz:.3} Hz by the end of the clip"),
            );
        }
        let top_harmonic = g.modes.iter().map(|m| m.harmonic).max().unwrap_or(1) as f64;
        let top_hz = top_harmonic * g.frequency_hz.max(end_hz);
        if top_hz >= scene.fps / 2.0 {
            c.fail(
                "gallop.frequency_hz",
                g.frequency_hz,
                format!(
                    "its highest harmonic ({top_hz:.2} Hz) must stay below half the frame rate ({} Hz)",
                    scene.fps / 2.0
                ),
            );
        }
        if 1.0 + g.growth_per_s * duration_s < 0.0 {
            c.fail(
                "gallop.growth_per_s",
                g.growth_per_s,
                "the amplitude would shrink below zero within the clip",
            );
        }
    }
}

/// The camera and the laser target.
fn check_camera(scene: &Scene, c: &mut Checker) {
    let cam = &scene.camera;
    if cam.width_px < 16 || cam.height_px < 16 {
        c.fail(
            "camera.width_px",
            format!("{}x{}", cam.width_px, cam.height_px),
            "the image must be at least 16x16 pixels",
        );
    }
    c.positive("camera.focal_mm", cam.focal_mm);
    c.positive("camera.pixel_um", cam.pixel_um);
    for (k, d) in cam.distortion.iter().enumerate() {
        c.finite(&format!("camera.distortion.{k}"), *d);
    }
    c.range("camera.elevation_deg", cam.elevation_deg, 2.0, 85.0);
    c.range("camera.yaw_deg", cam.yaw_deg, -75.0, 75.0);
    c.range("camera.roll_deg", cam.roll_deg, -45.0, 45.0);
    c.non_negative("camera.tripod_height_m", cam.tripod_height_m);
    // A readout longer than the frame interval would overlap the next frame's.
    let frame_ms = if scene.fps > 0.0 {
        1000.0 / scene.fps
    } else {
        0.0
    };
    c.range("camera.readout_ms", cam.readout_ms, 0.0, frame_ms.max(0.0));
    c.range(
        "camera.focus.magnification",
        cam.focus.magnification,
        -0.05,
        0.05,
    );
    c.range("camera.focus.defocus_px", cam.focus.defocus_px, 0.0, 5.0);
    c.positive("camera.focus.period_s", cam.focus.period_s);
    // The static background is drawn with a margin of at most 96 px round the view.
    c.range("camera.drift.pan_deg", cam.drift.pan_deg, -2.0, 2.0);
    c.range("camera.drift.tilt_deg", cam.drift.tilt_deg, -2.0, 2.0);
    if scene.laser_target.conductor >= scene.conductors.len() {
        c.fail(
            "laser_target.conductor",
            scene.laser_target.conductor,
            format!("there are {} conductors", scene.conductors.len()),
        );
    }
    let x = scene.laser_target.station_x_m;
    if !(x.is_finite() && x > 0.0 && x < scene.span.length_m) {
        c.fail(
            "laser_target.station_x_m",
            x,
            format!(
                "must lie inside the span, 0 < x < {} m",
                scene.span.length_m
            ),
        );
    }
}

/// The sensor streams and the tripod shake.
fn check_sensors(scene: &Scene, c: &mut Checker) {
    let s = &scene.sensors;
    c.positive("sensors.laser_rate_hz", s.laser_rate_hz);
    c.non_negative("sensors.range_sigma_m", s.range_sigma_m);
    c.finite("sensors.range_bias_m", s.range_bias_m);
    c.range("sensors.range_dropout", s.range_dropout, 0.0, 0.9);
    c.positive("sensors.gimbal_rate_hz", s.gimbal_rate_hz);
    c.non_negative("sensors.angle_sigma_arcsec", s.angle_sigma_arcsec);
    c.range("sensors.pitch_bias_deg", s.pitch_bias_deg, -5.0, 5.0);
    c.range("sensors.yaw_bias_deg", s.yaw_bias_deg, -5.0, 5.0);
    c.range(
        "sensors.span_azimuth_deg",
        s.span_azimuth_deg,
        -360.0,
        360.0,
    );
    c.range(
        "sensors.range_bias_sigma_m",
        s.range_bias_sigma_m,
        0.0,
        10.0,
    );
    c.range(
        "sensors.angle_bias_sigma_deg",
        s.angle_bias_sigma_deg,
        0.0,
        2.0,
    );
    c.range(
        "sensors.span_azimuth_survey_sigma_deg",
        s.span_azimuth_survey_sigma_deg,
        0.0,
        10.0,
    );
    c.range("shake.rms_deg", scene.shake.rms_deg, 0.0, 2.0);
    c.positive("shake.bandwidth_hz", scene.shake.bandwidth_hz);
}

/// Sky, light, optics and sensor noise.
fn check_look(scene: &Scene, c: &mut Checker) {
    let l = &scene.look;
    for (name, rgb) in [
        ("look.sky_zenith_rgb", l.sky_zenith_rgb),
        ("look.sky_horizon_rgb", l.sky_horizon_rgb),
        ("look.conductor_rgb", l.conductor_rgb),
    ] {
        for (k, v) in rgb.iter().enumerate() {
            c.range(&format!("{name}.{k}"), *v, 0.0, 1.0);
        }
    }
    c.range("look.cloud_cover", l.cloud_cover, 0.0, 1.0);
    c.range("look.cloud_brightness", l.cloud_brightness, 0.2, 2.0);
    c.range("look.exposure", l.exposure, 0.001, 4.0);
    c.range("look.read_noise", l.read_noise, 0.0, 0.5);
    c.range("look.shot_noise", l.shot_noise, 0.0, 0.5);
    c.range("look.psf_sigma_px", l.psf_sigma_px, 0.3, 5.0);
    c.range("look.vignetting", l.vignetting, 0.0, 0.9);
    let g = &l.glare;
    c.range("look.glare.bloom", g.bloom, 0.0, 10.0);
    c.range("look.glare.veil", g.veil, 0.0, 10.0);
    for (k, v) in g.centre.iter().enumerate() {
        c.range(&format!("look.glare.centre.{k}"), *v, -2.0, 3.0);
    }
    c.range("look.glare.radius", g.radius, 0.01, 2.0);
    for (k, v) in g.rgb.iter().enumerate() {
        c.range(&format!("look.glare.rgb.{k}"), *v, 0.0, 1.0);
    }
    let mut last_end_s = f64::NEG_INFINITY;
    for (k, e) in l.exposure_changes.iter().enumerate() {
        let p = |f: &str| format!("look.exposure_changes.{k}.{f}");
        c.finite(&p("t_s"), e.t_s);
        if e.t_s.is_finite() && e.t_s < last_end_s {
            c.fail(
                &p("t_s"),
                e.t_s,
                format!("the changes must be in time order, each after the last one ends ({last_end_s} s)"),
            );
        }
        c.non_negative(&p("ramp_s"), e.ramp_s);
        c.range(&p("gain"), e.gain, 0.05, 20.0);
        for (j, v) in e.wb_rgb.iter().enumerate() {
            c.range(&p(&format!("wb_rgb.{j}")), *v, 0.2, 5.0);
        }
        last_end_s = e.t_s + e.ramp_s;
    }
}

/// Snow, fog and clutter.
fn check_weather(scene: &Scene, c: &mut Checker) {
    let w = &scene.weather;
    if w.snow_flakes > 200_000 {
        c.fail("weather.snow_flakes", w.snow_flakes, "at most 200000");
    }
    c.range("weather.snow_size_px", w.snow_size_px, 0.5, 40.0);
    c.range("weather.snow_fall_px_s", w.snow_fall_px_s, 0.0, 5000.0);
    c.range(
        "weather.snow_drift_px_s",
        w.snow_drift_px_s,
        -5000.0,
        5000.0,
    );
    c.non_negative("weather.visibility_m", w.visibility_m);
    if w.rain.drops > 200_000 {
        c.fail("weather.rain.drops", w.rain.drops, "at most 200000");
    }
    c.range("weather.rain.fall_px_s", w.rain.fall_px_s, 10.0, 50_000.0);
    c.range("weather.rain.slant_deg", w.rain.slant_deg, -45.0, 45.0);
    c.range("weather.rain.width_px", w.rain.width_px, 0.3, 10.0);
    c.range("weather.rain.opacity", w.rain.opacity, 0.0, 1.0);
    c.range(
        "clutter.ridge_height_deg",
        scene.clutter.ridge_height_deg,
        0.0,
        30.0,
    );
    if scene.clutter.trees > 50 {
        c.fail("clutter.trees", scene.clutter.trees, "at most 50");
    }
    c.range(
        "clutter.tree_height_frac",
        scene.clutter.tree_height_frac,
        0.0,
        1.0,
    );
    c.range("clutter.tree_snow", scene.clutter.tree_snow, 0.0, 1.0);
    if let Some(f) = &scene.clutter.far_line {
        c.range("clutter.far_line.behind_m", f.behind_m, 1.0, 5000.0);
        if !(1..=12).contains(&f.wires) {
            c.fail("clutter.far_line.wires", f.wires, "1 to 12");
        }
        c.range("clutter.far_line.lowest_z_m", f.lowest_z_m, 1.0, 500.0);
        c.range("clutter.far_line.spacing_m", f.spacing_m, 0.0, 100.0);
        c.range("clutter.far_line.sag_m", f.sag_m, 0.0, 100.0);
        c.range("clutter.far_line.diameter_m", f.diameter_m, 0.001, 0.2);
    }
}

/// The occluders.
fn check_occluders(scene: &Scene, c: &mut Checker) {
    for (k, o) in scene.occluders.iter().enumerate() {
        if o.conductor >= scene.conductors.len() {
            c.fail(
                &format!("occluders.{k}.conductor"),
                o.conductor,
                format!("there are {} conductors", scene.conductors.len()),
            );
        }
        c.range(&format!("occluders.{k}.fraction"), o.fraction, 0.01, 0.9);
        c.range(&format!("occluders.{k}.position"), o.position, 0.0, 1.0);
        c.finite(&format!("occluders.{k}.start_s"), o.start_s);
        c.finite(&format!("occluders.{k}.end_s"), o.end_s);
        if o.end_s <= o.start_s {
            c.fail(
                &format!("occluders.{k}.end_s"),
                o.end_s,
                format!("must be after start_s = {}", o.start_s),
            );
        }
    }
}

/// The recording: a bitrate a video codec can use, timing faults only in a video (PNG frames
/// carry no timestamps), jitter under a quarter frame so frames stay in order and on their
/// slots, and a drop or repeat period that leaves frames to measure.
fn check_recording(scene: &Scene, c: &mut Checker) {
    use super::VideoCodec;
    let r = &scene.recording;
    c.range("recording.bitrate_mbps", r.bitrate_mbps, 0.1, 100.0);
    c.range("recording.clock_sigma_ppm", r.clock_sigma_ppm, 0.0, 1000.0);
    let quarter_ms = 250.0 / scene.fps;
    if scene.fps.is_finite() && scene.fps > 0.0 {
        c.range("recording.jitter_ms", r.jitter_ms, 0.0, quarter_ms);
    }
    for (field, every) in [
        ("recording.drop_every", r.drop_every),
        ("recording.duplicate_every", r.duplicate_every),
    ] {
        if every == 1 {
            c.fail(field, every, "must be 0 (none) or at least 2");
        }
    }
    let faults = r.drop_every > 0 || r.duplicate_every > 0 || r.jitter_ms > 0.0;
    if faults && r.codec == VideoCodec::Png {
        c.fail(
            "recording.codec",
            "\"png\"",
            "frame drops, repeats and jitter need a video (\"h264\" or \"h265\"): PNG frames carry no timestamps",
        );
    }
}

/// Collects the first failed check.
#[derive(Default)]
struct Checker {
    first: Option<SimError>,
}

impl Checker {
    fn ok(&self) -> bool {
        self.first.is_none()
    }

    fn fail(&mut self, field: &str, value: impl std::fmt::Display, message: impl Into<String>) {
        if self.first.is_none() {
            self.first = Some(SimError::invalid(field, value, message));
        }
    }

    fn finite(&mut self, field: &str, v: f64) {
        if !v.is_finite() {
            self.fail(field, v, "must be a finite number");
        }
    }

    fn positive(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.fail(field, v, "must be a finite number > 0");
        }
    }

    fn non_negative(&mut self, field: &str, v: f64) {
        if !(v.is_finite() && v >= 0.0) {
            self.fail(field, v, "must be a finite number >= 0");
        }
    }

    fn range(&mut self, field: &str, v: f64, lo: f64, hi: f64) {
        if !(v.is_finite() && v >= lo && v <= hi) {
            self.fail(field, v, format!("must lie in {lo} ..= {hi}"));
        }
    }

    fn finish(self) -> Result<(), SimError> {
        self.first.map_or(Ok(()), Err)
    }
}
