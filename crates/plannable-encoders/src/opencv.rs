//! OpenCV's bilinear resize of uint8 images (`cv2.resize(img, (w, h),
//! interpolation=cv2.INTER_LINEAR)`), reproduced bit for bit: the
//! evaluation transform of VideoMAEv2 resizes its decoded frames with it.
//!
//! From OpenCV's `imgproc/src/resize.cpp` (`resize`, `HResizeLinear`,
//! `VResizeLinearVec_32s8u`): source coordinate `f = (d + 0.5) * s - 0.5` in
//! float32 with `s = 1 / (dst / src)`, `i = floor(f)`, weights `round((1 -
//! (f - i)) * 2048)` and `round((f - i) * 2048)` (to nearest, ties to even)
//! clamped at the borders; the horizontal pass sums `pixel * weight` in
//! integers, the vertical pass computes `((b0 * (h0 >> 4)) >> 16) + ((b1 *
//! (h1 >> 4)) >> 16)`, adds 2, shifts right by 2 and saturates to uint8, as
//! its SIMD kernels do (its scalar fallback rounds differently, by one grey
//! level on about an eighth of the pixels).

use tch::{Kind, Tensor};

/// The fixed-point weights' scale, `INTER_RESIZE_COEF_SCALE`.
const ONE: f32 = 2048.0;

/// Per output coordinate: the first source index and the two weights.
fn taps(src: usize, dst: usize) -> Vec<(usize, i32, i32)> {
    let scale = 1.0 / (dst as f64 / src as f64);
    (0..dst)
        .map(|d| {
            let f = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut i = f.floor() as i64;
            let mut frac = f - i as f32;
            if i < 0 {
                (i, frac) = (0, 0.0);
            }
            if i >= src as i64 - 1 {
                (i, frac) = (src as i64 - 1, 0.0);
            }
            let w0 = ((1.0 - frac) * ONE).round_ties_even() as i32;
            let w1 = (frac * ONE).round_ties_even() as i32;
            (i as usize, w0, w1)
        })
        .collect()
}

/// Resizes `uint8 [N, C, H, W]` images (on the CPU) to `[N, C, height, width]`.
pub(crate) fn resize_linear(images: &Tensor, height: i64, width: i64) -> Tensor {
    let s = images.size();
    let (n, c, h, w) = (s[0] as usize, s[1] as usize, s[2] as usize, s[3] as usize);
    let (oh, ow) = (height as usize, width as usize);
    let src = Vec::<u8>::try_from(images.to_kind(Kind::Uint8).contiguous().flatten(0, -1))
        .expect("uint8 images");
    let (xs, ys) = (taps(w, ow), taps(h, oh));
    let mut out = vec![0u8; n * c * oh * ow];
    let mut rows = vec![0i32; h * ow];
    for plane in 0..n * c {
        let image = &src[plane * h * w..(plane + 1) * h * w];
        for y in 0..h {
            let line = &image[y * w..(y + 1) * w];
            for (x, &(i, w0, w1)) in xs.iter().enumerate() {
                let next = line[(i + 1).min(w - 1)] as i32;
                rows[y * ow + x] = line[i] as i32 * w0 + next * w1;
            }
        }
        let target = &mut out[plane * oh * ow..(plane + 1) * oh * ow];
        for (y, &(i, b0, b1)) in ys.iter().enumerate() {
            let (r0, r1) = (i * ow, (i + 1).min(h - 1) * ow);
            for x in 0..ow {
                let top = ((b0 * (rows[r0 + x] >> 4)) >> 16) + ((b1 * (rows[r1 + x] >> 4)) >> 16);
                target[y * ow + x] = ((top + 2) >> 2).clamp(0, 255) as u8;
            }
        }
    }
    Tensor::from_slice(&out).view([s[0], s[1], height, width])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_taps_follow_the_half_pixel_grid_and_clamp_at_the_borders() {
        // 4 -> 2: source centres 0.5 and 2.5, halfway between two pixels.
        assert_eq!(taps(4, 2), vec![(0, 1024, 1024), (2, 1024, 1024)]);
        // 2 -> 4: -0.25 clamps to pixel 0, 1.25 clamps to the last.
        assert_eq!(
            taps(2, 4),
            vec![(0, 2048, 0), (0, 1536, 512), (0, 512, 1536), (1, 2048, 0)]
        );
    }

    #[test]
    fn a_constant_image_stays_constant_and_an_identity_resize_is_exact() {
        let flat = Tensor::full([1, 1, 7, 9], 200, (Kind::Uint8, tch::Device::Cpu));
        let v = Vec::<u8>::try_from(resize_linear(&flat, 5, 4).flatten(0, -1)).unwrap();
        assert!(v.iter().all(|&p| p == 200), "{v:?}");
        let ramp = Tensor::arange(30, (Kind::Uint8, tch::Device::Cpu)).view([1, 1, 5, 6]);
        assert!(resize_linear(&ramp, 5, 6).equal(&ramp));
    }
}
