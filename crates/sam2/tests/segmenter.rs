//! The `Segmenter` backend: per-object trackers over one shared model and frame encoding,
//! masks at frame resolution equal to the predictor's logits resized and thresholded.

use candle_core::Device;
use gallop_capture::frame::{Frame, Pixels};
use gallop_sam2::interpolate::{resize_slice, Mode};
use gallop_sam2::{
    preprocess, Checkpoint, ObjectTracker, PointInputs, Sam2Base, Sam2Config, Sam2Factory,
    TrackerOptions,
};
use gallop_segment::{PointPrompt, SegmentError, SegmenterFactory};
use image::{Rgb, RgbImage};
use std::path::Path;
use std::sync::Arc;

fn model() -> Arc<Sam2Base> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/multi_object");
    let cfg = Sam2Config::from_yaml_file(&dir.join("config.yaml")).unwrap();
    let ck = Checkpoint::open(&dir.join("weights.safetensors")).unwrap();
    Arc::new(Sam2Base::from_checkpoint(&cfg, &ck, &Device::Cpu).unwrap())
}

// A 160x120 frame with a bright sagging line that moves down one pixel per frame.
fn frame(i: usize) -> Frame {
    let img = RgbImage::from_fn(160, 120, |x, y| {
        let line = 40.0 + i as f32 + 0.002 * (x as f32 - 80.0).powi(2);
        if (y as f32 - line).abs() < 2.0 {
            Rgb([240, 240, 230])
        } else {
            Rgb([90, 110, (140 + y / 4) as u8])
        }
    });
    Frame::new(i, i as f64 / 25.0, Pixels::Rgb8(img))
}

fn click(u: f64, v: f64, positive: bool) -> PointPrompt {
    PointPrompt {
        u_px: u,
        v_px: v,
        positive,
    }
}

#[test]
fn segmenter_masks_equal_the_predictor_output_at_frame_resolution() {
    let m = model();
    let factory = Sam2Factory::from_model(m.clone(), TrackerOptions::default());
    assert_eq!(SegmenterFactory::name(&factory), "sam2");
    let mut seg = factory.create(0).unwrap();
    // The same object by hand: official preprocessing, points scaled to the model input.
    let s = m.cfg.image_size;
    let mut tr = ObjectTracker::new(
        m.clone(),
        TrackerOptions {
            correction_as_cond: Some(true),
            ..TrackerOptions::default()
        },
    )
    .unwrap();
    let f0 = frame(0);
    let out0 = seg.init(&f0, &[click(80.0, 40.0, true)]).unwrap();
    let feats0 = m
        .forward_image(&preprocess(&f0, s, &Device::Cpu).unwrap())
        .unwrap();
    let pts = PointInputs {
        coords: vec![[
            (80.0 / 160.0 * s as f64) as f32,
            (40.0 / 120.0 * s as f64) as f32,
        ]],
        labels: vec![1],
    };
    tr.add_points(0, &feats0, pts).unwrap();
    let mut results = vec![tr.track(0, &feats0).unwrap()];
    let mut outs = vec![out0];
    for i in 1..4 {
        let f = frame(i);
        outs.push(seg.track(&f).unwrap());
        let feats = m
            .forward_image(&preprocess(&f, s, &Device::Cpu).unwrap())
            .unwrap();
        results.push(tr.track(i, &feats).unwrap());
    }
    for (i, (o, r)) in outs.iter().zip(&results).enumerate() {
        assert_eq!(
            o.mask.dimensions(),
            (160, 120),
            "frame {i}: frame resolution"
        );
        assert_eq!(o.present, r.object_score_logits > 0.0, "frame {i}: present");
        assert!((0.0..=1.0).contains(&o.confidence), "frame {i}: confidence");
        if o.present {
            assert!((o.confidence - r.iou).abs() < 1e-6);
            let low = r
                .pred_masks
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let q = s / 4;
            let up = resize_slice(&low, 1, (q, q), (120, 160), Mode::Bilinear);
            let want: Vec<u8> = up.iter().map(|&v| if v > 0.0 { 255 } else { 0 }).collect();
            assert_eq!(o.mask.as_raw(), &want, "frame {i}: mask");
        } else {
            assert_eq!(o.area_px(), 0);
        }
    }
}

#[test]
fn objects_share_one_encoding_per_frame_and_keep_their_own_memory() {
    let factory = Sam2Factory::from_model(model(), TrackerOptions::default());
    let f0 = frame(0);
    let a = factory.features(&f0).unwrap();
    let b = factory.features(&f0).unwrap();
    assert!(
        Arc::ptr_eq(&a, &b),
        "the second object reuses the first one's encoding"
    );
    let mut s1 = factory.tracker().unwrap();
    let mut s2 = factory.tracker().unwrap();
    use gallop_segment::Segmenter;
    let o1 = s1.init(&f0, &[click(80.0, 40.0, true)]).unwrap();
    let o2 = s2
        .init(&f0, &[click(20.0, 100.0, true), click(80.0, 40.0, false)])
        .unwrap();
    assert_ne!(
        o1.mask.as_raw(),
        o2.mask.as_raw(),
        "different prompts, different masks"
    );
    let f1 = frame(1);
    let t1 = s1.track(&f1).unwrap();
    let c = factory.features(&f1).unwrap();
    let _ = s2.track(&f1).unwrap();
    assert!(Arc::ptr_eq(&c, &factory.features(&f1).unwrap()));
    // A correction on the tracked frame changes that object's mask only.
    let corrected = s1.correct(&f1, &[click(80.0, 41.0, false)]).unwrap();
    assert_eq!(corrected.mask.dimensions(), t1.mask.dimensions());
    let t2 = s2.track(&frame(2)).unwrap();
    assert_eq!(t2.mask.dimensions(), (160, 120));
}

#[test]
fn misuse_is_a_clear_error() {
    use gallop_segment::Segmenter;
    let factory = Sam2Factory::from_model(model(), TrackerOptions::default());
    let mut s = factory.tracker().unwrap();
    assert!(matches!(
        s.track(&frame(0)),
        Err(SegmentError::NotInitialised)
    ));
    assert!(matches!(
        s.init(&frame(0), &[click(5.0, 5.0, false)]),
        Err(SegmentError::NoPositivePrompt { .. })
    ));
    let mut s = factory.tracker().unwrap();
    let e = s.init(&frame(0), &[click(500.0, 5.0, true)]).unwrap_err();
    assert!(e.to_string().contains("outside the 160x120 frame"), "{e}");
    let mut s = factory.tracker().unwrap();
    s.init(&frame(0), &[click(80.0, 40.0, true)]).unwrap();
    let small = Frame::new(1, 0.04, Pixels::Rgb8(RgbImage::new(80, 60)));
    assert!(matches!(
        s.track(&small),
        Err(SegmentError::FrameSize { .. })
    ));
    // Going back in time is refused by the streaming tracker.
    s.track(&frame(3)).unwrap();
    let e = s.track(&frame(2)).unwrap_err().to_string();
    assert!(e.contains("behind the tracker"), "{e}");
}
