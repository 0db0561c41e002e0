//! A mask as vertical runs per image column, with connected components and closing on runs.
//!
//! A conductor's mask is a thin band crossing the frame: a few thousand pixels in a 1280x720
//! image. Working on runs (per column, the maximal vertical stretches of mask pixels) makes the
//! clean-up cost proportional to the mask, not to the frame: one pass over the bytes (skipping
//! empty words) builds the runs, and connected components are a union-find over runs that touch
//! in adjacent columns. `imageproc::region_labelling::connected_components` on the full frame
//! gives the same components (the tests check it) but costs milliseconds per mask, which the
//! throughput target (>= 250 frames/s per conductor) cannot afford.

use image::GrayImage;

/// One vertical run of mask pixels: rows `v0..=v1` of a column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Run {
    /// First row.
    pub v0: u32,
    /// Last row (inclusive).
    pub v1: u32,
}

impl Run {
    /// Number of pixels.
    pub fn len(&self) -> u32 {
        self.v1 - self.v0 + 1
    }

    /// Runs are never empty; present for API symmetry with `len`.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Centre row (pixel-centre convention).
    pub fn mid(&self) -> f64 {
        0.5 * (self.v0 as f64 + self.v1 as f64)
    }
}

/// The runs of a mask, column by column.
#[derive(Debug, Clone, Default)]
pub struct MaskColumns {
    width: u32,
    height: u32,
    /// `starts[u]..starts[u + 1]` indexes `runs` for column `u`.
    starts: Vec<u32>,
    runs: Vec<Run>,
}

impl MaskColumns {
    /// The runs of every non-zero pixel of `mask`.
    pub fn from_mask(mask: &GrayImage) -> Self {
        let (w, h) = mask.dimensions();
        let raw = mask.as_raw();
        // Pixels in row order, so that each column's rows arrive sorted.
        let mut px: Vec<(u32, u32)> = Vec::new();
        for v in 0..h {
            let row = &raw[(v * w) as usize..((v + 1) * w) as usize];
            let mut u = 0usize;
            let chunks = row.chunks_exact(8);
            let tail_start = row.len() - chunks.remainder().len();
            for chunk in chunks {
                if u64::from_ne_bytes(chunk.try_into().expect("8 bytes")) != 0 {
                    for (k, &b) in chunk.iter().enumerate() {
                        if b != 0 {
                            px.push(((u + k) as u32, v));
                        }
                    }
                }
                u += 8;
            }
            for (k, &b) in row[tail_start..].iter().enumerate() {
                if b != 0 {
                    px.push(((tail_start + k) as u32, v));
                }
            }
        }
        Self::from_pixels(w, h, &px)
    }

    /// Builds the runs from pixel coordinates `(u, v)` listed in row order (or any order where
    /// each column's rows increase).
    pub fn from_pixels(width: u32, height: u32, px: &[(u32, u32)]) -> Self {
        let mut counts = vec![0u32; width as usize + 1];
        for &(u, _) in px {
            counts[u as usize + 1] += 1;
        }
        for i in 1..counts.len() {
            counts[i] += counts[i - 1];
        }
        let mut sorted = vec![0u32; px.len()];
        let mut fill = counts.clone();
        for &(u, v) in px {
            sorted[fill[u as usize] as usize] = v;
            fill[u as usize] += 1;
        }
        let mut starts = Vec::with_capacity(width as usize + 1);
        let mut runs = Vec::new();
        for u in 0..width as usize {
            starts.push(runs.len() as u32);
            let col = &sorted[counts[u] as usize..counts[u + 1] as usize];
            let mut i = 0;
            while i < col.len() {
                let v0 = col[i];
                let mut v1 = v0;
                while i + 1 < col.len() && col[i + 1] <= v1 + 1 {
                    i += 1;
                    v1 = v1.max(col[i]);
                }
                runs.push(Run { v0, v1 });
                i += 1;
            }
        }
        starts.push(runs.len() as u32);
        MaskColumns {
            width,
            height,
            starts,
            runs,
        }
    }

    /// Frame width.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Frame height.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The runs of column `u` (top to bottom).
    pub fn column(&self, u: u32) -> &[Run] {
        if u >= self.width {
            return &[];
        }
        &self.runs[self.starts[u as usize] as usize..self.starts[u as usize + 1] as usize]
    }

    /// Total number of mask pixels.
    pub fn area_px(&self) -> usize {
        self.runs.iter().map(|r| r.len() as usize).sum()
    }

    /// Number of runs.
    pub fn n_runs(&self) -> usize {
        self.runs.len()
    }

    /// The first and last column holding any run.
    pub fn u_extent(&self) -> Option<(u32, u32)> {
        let first = (0..self.width).find(|&u| !self.column(u).is_empty())?;
        let last = (0..self.width)
            .rev()
            .find(|&u| !self.column(u).is_empty())?;
        Some((first, last))
    }

    /// Fills gaps of at most `gap_px` rows between runs of the same column (a closing across the
    /// conductor, which removes the holes a backend leaves inside a wide mask).
    pub fn close_vertical(&mut self, gap_px: u32) {
        if gap_px == 0 {
            return;
        }
        let mut runs = Vec::with_capacity(self.runs.len());
        let mut starts = Vec::with_capacity(self.starts.len());
        for u in 0..self.width {
            starts.push(runs.len() as u32);
            let mut cur: Option<Run> = None;
            for &r in self.column(u) {
                match cur {
                    Some(c) if r.v0 <= c.v1 + gap_px + 1 => {
                        cur = Some(Run {
                            v0: c.v0,
                            v1: c.v1.max(r.v1),
                        })
                    }
                    Some(c) => {
                        runs.push(c);
                        cur = Some(r);
                    }
                    None => cur = Some(r),
                }
            }
            if let Some(c) = cur {
                runs.push(c);
            }
        }
        starts.push(runs.len() as u32);
        self.runs = runs;
        self.starts = starts;
    }

    /// 8-connected components: a component id per run (same order as the runs, column by
    /// column) and each component's area in pixels.
    pub fn components(&self) -> (Vec<u32>, Vec<usize>) {
        let n = self.runs.len();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                p[x as usize] = p[p[x as usize] as usize];
                x = p[x as usize];
            }
            x
        }
        for u in 1..self.width {
            let (a0, a1) = (
                self.starts[u as usize - 1] as usize,
                self.starts[u as usize] as usize,
            );
            let b1 = self.starts[u as usize + 1] as usize;
            // Two sorted run lists: merge-walk, linking runs that overlap with one row of slack
            // (8-connectivity).
            let (mut i, mut j) = (a0, a1);
            while i < a1 && j < b1 {
                let (ra, rb) = (self.runs[i], self.runs[j]);
                if ra.v1 + 1 >= rb.v0 && rb.v1 + 1 >= ra.v0 {
                    let (x, y) = (find(&mut parent, i as u32), find(&mut parent, j as u32));
                    if x != y {
                        parent[x.max(y) as usize] = x.min(y);
                    }
                }
                if ra.v1 < rb.v1 {
                    i += 1;
                } else {
                    j += 1;
                }
            }
        }
        let mut id = vec![u32::MAX; n];
        let mut areas = Vec::new();
        let mut label = vec![0u32; n];
        for (k, slot) in label.iter_mut().enumerate() {
            let root = find(&mut parent, k as u32) as usize;
            if id[root] == u32::MAX {
                id[root] = areas.len() as u32;
                areas.push(0);
            }
            *slot = id[root];
            areas[id[root] as usize] += self.runs[k].len() as usize;
        }
        (label, areas)
    }

    /// Keeps only the runs for which `keep(run_index)` is true.
    pub fn retain_runs(&mut self, mut keep: impl FnMut(usize) -> bool) {
        let mut runs = Vec::with_capacity(self.runs.len());
        let mut starts = Vec::with_capacity(self.starts.len());
        let mut k = 0usize;
        for u in 0..self.width as usize {
            starts.push(runs.len() as u32);
            let end = self.starts[u + 1] as usize;
            while k < end {
                if keep(k) {
                    runs.push(self.runs[k]);
                }
                k += 1;
            }
        }
        starts.push(runs.len() as u32);
        self.runs = runs;
        self.starts = starts;
    }

    /// Removes connected components smaller than `min_px` pixels and smaller than `min_frac` of
    /// the largest one (snow flakes, speckle a backend picked up).
    pub fn remove_small_components(&mut self, min_px: usize, min_frac: f64) {
        let (label, areas) = self.components();
        let largest = areas.iter().copied().max().unwrap_or(0);
        let floor = (min_px as f64).max(min_frac * largest as f64);
        self.retain_runs(|k| areas[label[k] as usize] as f64 >= floor);
    }

    /// Paints the runs into a 0/255 mask of the frame's size.
    pub fn to_mask(&self) -> GrayImage {
        let mut m = GrayImage::new(self.width, self.height);
        for u in 0..self.width {
            for r in self.column(u) {
                for v in r.v0..=r.v1 {
                    m.put_pixel(u, v, image::Luma([255]));
                }
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Luma;
    use imageproc::region_labelling::{connected_components, Connectivity};
    use rand::{Rng, SeedableRng};

    #[test]
    fn runs_match_the_mask() {
        let mut m = GrayImage::new(37, 20);
        for (u, v) in [(0, 0), (0, 1), (0, 3), (36, 19), (10, 5), (10, 6), (10, 7)] {
            m.put_pixel(u, v, Luma([255]));
        }
        let c = MaskColumns::from_mask(&m);
        assert_eq!(c.column(0), &[Run { v0: 0, v1: 1 }, Run { v0: 3, v1: 3 }]);
        assert_eq!(c.column(10), &[Run { v0: 5, v1: 7 }]);
        assert_eq!(c.column(36), &[Run { v0: 19, v1: 19 }]);
        assert_eq!(c.area_px(), 7);
        assert_eq!(c.u_extent(), Some((0, 36)));
        assert_eq!(c.to_mask(), m);
    }

    #[test]
    fn components_agree_with_imageproc_on_random_masks() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for _ in 0..20 {
            let mut m = GrayImage::new(61, 23);
            for p in m.pixels_mut() {
                if rng.random::<f64>() < 0.3 {
                    *p = Luma([255]);
                }
            }
            let cols = MaskColumns::from_mask(&m);
            let (label, areas) = cols.components();
            let reference = connected_components(&m, Connectivity::Eight, Luma([0u8]));
            let n_ref = reference.pixels().map(|p| p.0[0]).max().unwrap_or(0) as usize;
            assert_eq!(areas.len(), n_ref);
            // Same partition: pixels of one run share a reference label, and two runs share our
            // label exactly when they share the reference label.
            let mut k = 0;
            let mut ref_of_run = Vec::new();
            for u in 0..61 {
                for r in cols.column(u) {
                    let l = reference.get_pixel(u, r.v0).0[0];
                    for v in r.v0..=r.v1 {
                        assert_eq!(reference.get_pixel(u, v).0[0], l);
                    }
                    ref_of_run.push(l);
                    k += 1;
                }
            }
            assert_eq!(k, label.len());
            for a in 0..k {
                for b in 0..k {
                    assert_eq!(label[a] == label[b], ref_of_run[a] == ref_of_run[b]);
                }
            }
        }
    }

    #[test]
    fn small_components_and_holes_are_cleaned() {
        let mut m = GrayImage::new(100, 30);
        for u in 0..100 {
            for v in 10..14 {
                if v != 12 || u % 7 != 0 {
                    m.put_pixel(u, v, Luma([255])); // a band with pinholes
                }
            }
        }
        m.put_pixel(50, 25, Luma([255])); // a speck
        let mut c = MaskColumns::from_mask(&m);
        c.close_vertical(1);
        c.remove_small_components(4, 0.01);
        assert_eq!(c.area_px(), 400);
        assert!((0..100).all(|u| c.column(u) == [Run { v0: 10, v1: 13 }]));
    }
}
