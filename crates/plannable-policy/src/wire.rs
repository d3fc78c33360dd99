//! The openpi request and reply of one proposal, shared by the client side
//! (`crate::remote`) and the built-in policy's server (`crate::serve`).
//!
//! A request is a msgpack map with openpi's LIBERO-style keys by default
//! ([`ObservationKeys`]): `observation/image` (uint8 224x224x3, HWC),
//! `observation/state` (float32, the 7-d state), `prompt` (the task's
//! instruction), and, where the server's metadata announces a
//! `noise_shape`, `noise` (float32 of that shape). A reply carries
//! `actions` (`[horizon, 4]`, float32 or float64).

use plannable_openpi::msgpack_numpy::{map_get, NdArray};
use rmpv::Value;
use tch::{Kind, Tensor};

/// The side of the square image openpi's models take.
pub const IMAGE_SIDE: u32 = 224;
/// The request key of the proposal's noise.
pub const NOISE_KEY: &str = "noise";
/// The reply key of the chunk.
pub const ACTIONS_KEY: &str = "actions";

/// The keys a request's entries go under.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ObservationKeys {
    /// The camera image.
    pub image: String,
    /// The 7-d state.
    pub state: String,
    /// The instruction.
    pub prompt: String,
}

impl Default for ObservationKeys {
    /// openpi's LIBERO names (`examples/libero/main.py`).
    fn default() -> Self {
        ObservationKeys {
            image: "observation/image".into(),
            state: "observation/state".into(),
            prompt: "prompt".into(),
        }
    }
}

/// `rgb` (`height × width × 3`) resized to 224x224 with antialiased
/// bilinear filtering (libtorch's `_upsample_bilinear2d_aa`, the triangle
/// filter widened by the scale factor that PIL's `BILINEAR` resize uses;
/// openpi-client's `resize_with_pad` uses PIL `BILINEAR`). A square image
/// needs no padding; others are letterboxed as `resize_with_pad` does:
/// scaled to fit, centred, zero-padded.
pub fn resize_for_policy(rgb: &[u8], width: u32, height: u32) -> Vec<u8> {
    let side = f64::from(IMAGE_SIDE);
    let ratio = (f64::from(width) / side).max(f64::from(height) / side);
    let (w, h) = (
        (f64::from(width) / ratio) as i64,
        (f64::from(height) / ratio) as i64,
    );
    let image = Tensor::from_slice(rgb)
        .view([1, i64::from(height), i64::from(width), 3])
        .permute([0, 3, 1, 2])
        .to_kind(Kind::Float);
    let resized = if (w, h) == (i64::from(width), i64::from(height)) {
        image
    } else {
        image.internal_upsample_bilinear2d_aa([h, w], false, None, None)
    };
    let resized = resized.round().clamp(0.0, 255.0).to_kind(Kind::Uint8);
    let side = i64::from(IMAGE_SIDE);
    let canvas = Tensor::zeros([1, 3, side, side], (Kind::Uint8, tch::Device::Cpu));
    let (top, left) = ((side - h) / 2, (side - w) / 2);
    canvas.narrow(2, top, h).narrow(3, left, w).copy_(&resized);
    Vec::<u8>::try_from(canvas.permute([0, 2, 3, 1]).contiguous().reshape([-1]))
        .expect("uint8 pixels")
}

/// One request: the image (already 224x224), the state, the prompt and the noise.
pub fn request(
    keys: &ObservationKeys,
    image: Option<Vec<u8>>,
    state: &[f32; 7],
    prompt: &str,
    noise: Option<(&[f32], (usize, usize))>,
) -> Value {
    let side = IMAGE_SIDE as usize;
    let mut entries = Vec::new();
    if let Some(pixels) = image {
        let image = NdArray::from_u8(vec![side, side, 3], pixels).expect("224x224x3 pixels");
        entries.push((Value::from(keys.image.as_str()), image.to_value()));
    }
    let state = NdArray::from_f32(vec![7], state).expect("7 values");
    entries.push((Value::from(keys.state.as_str()), state.to_value()));
    entries.push((Value::from(keys.prompt.as_str()), Value::from(prompt)));
    if let Some((values, (h, d))) = noise {
        let noise = NdArray::from_f32(vec![h, d], values).expect("noise of its shape");
        entries.push((Value::from(NOISE_KEY), noise.to_value()));
    }
    Value::Map(entries)
}

/// The chunk of a reply, which must hold `actions` of shape `[H, 4]` with
/// float32 or float64 values; the error says what was expected.
pub fn reply_chunk(reply: &Value) -> Result<(Vec<f32>, usize), String> {
    let expected = "an `actions` array of shape [horizon, 4] (float32 or float64)";
    let actions = map_get(reply, ACTIONS_KEY)
        .ok_or_else(|| format!("a reply without `actions` where {expected} was expected"))?;
    let array = match NdArray::from_value(actions) {
        Some(Ok(array)) => array,
        Some(Err(e)) => return Err(format!("`actions` that do not decode ({e})")),
        None => {
            return Err(format!(
                "`actions` that are no array where {expected} was expected"
            ))
        }
    };
    if array.shape.len() != 2 || array.shape[1] != 4 {
        return Err(format!(
            "`actions` of shape {:?} where {expected} was expected",
            array.shape
        ));
    }
    let values = array.to_f32().map_err(|_| {
        format!(
            "`actions` of dtype {} where {expected} was expected",
            array.dtype
        )
    })?;
    Ok((values, array.shape[0]))
}

/// An `[h, d]` float array under `key` of `obs`, if present; the error says
/// what was expected.
pub fn float_array(obs: &Value, key: &str, shape: &[usize]) -> Result<Option<Vec<f32>>, String> {
    let Some(value) = map_get(obs, key) else {
        return Ok(None);
    };
    let wanted = format!("`{key}` as a float32 array of shape {shape:?}");
    match NdArray::from_value(value) {
        Some(Ok(array)) if array.shape == shape => array
            .to_f32()
            .map(Some)
            .map_err(|_| format!("{wanted}, not dtype {}", array.dtype)),
        Some(Ok(array)) => Err(format!("{wanted}, not shape {:?}", array.shape)),
        _ => Err(format!("{wanted}, not {value}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_render_is_resized_without_padding_and_a_flat_image_stays_flat() {
        let grey = vec![77u8; 256 * 256 * 3];
        let out = resize_for_policy(&grey, 256, 256);
        assert_eq!(out.len(), 224 * 224 * 3);
        assert!(out.iter().all(|&v| v == 77));
        // A wide image is letterboxed: black rows above and below.
        let wide = vec![200u8; 448 * 224 * 3];
        let out = resize_for_policy(&wide, 448, 224);
        assert_eq!(out[0], 0, "top row padded");
        assert_eq!(out[(112 * 224 + 112) * 3], 200, "centre kept");
    }

    #[test]
    fn replies_must_carry_actions_of_four_values_per_step() {
        let ok = Value::Map(vec![(
            Value::from("actions"),
            NdArray::from_f32(vec![2, 4], &[0.5; 8]).unwrap().to_value(),
        )]);
        assert_eq!(reply_chunk(&ok).unwrap(), (vec![0.5; 8], 2));
        let none = Value::Map(vec![]);
        assert!(reply_chunk(&none)
            .unwrap_err()
            .contains("without `actions`"));
        let seven = Value::Map(vec![(
            Value::from("actions"),
            NdArray::from_f32(vec![2, 7], &[0.0; 14])
                .unwrap()
                .to_value(),
        )]);
        let err = reply_chunk(&seven).unwrap_err();
        assert!(
            err.contains("[2, 7]") && err.contains("[horizon, 4]"),
            "{err}"
        );
        let ints = Value::Map(vec![(
            Value::from("actions"),
            NdArray::new("<i8", vec![1, 4], vec![0; 32])
                .unwrap()
                .to_value(),
        )]);
        assert!(reply_chunk(&ints).unwrap_err().contains("dtype <i8"));
    }
}
