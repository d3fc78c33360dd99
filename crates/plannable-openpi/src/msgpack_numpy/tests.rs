//! Byte-level test vectors from openpi's Python msgpack-numpy
//! (docs: vla-openpi-bridge.md section 1.2, verified against the wheels).

use rmpv::Value;

use super::*;

fn hex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

const STATE_PROMPT: &str = "82b16f62736572766174696f6e2f737461746584c40b5f5f6e6461727261795f5fc3c40464617461c4080000003f000080bfc4056474797065a33c6634c40573686170659102a670726f6d7074a26869";

fn state_prompt() -> Value {
    Value::Map(vec![
        (
            Value::from("observation/state"),
            NdArray::from_f32(vec![2], &[0.5, -1.0]).unwrap().to_value(),
        ),
        (Value::from("prompt"), Value::from("hi")),
    ])
}

#[test]
fn encodes_state_and_prompt_like_python() {
    assert_eq!(pack(&state_prompt()), hex(STATE_PROMPT));
}

#[test]
fn decodes_state_and_prompt_like_python() {
    let value = unpack(&hex(STATE_PROMPT)).unwrap();
    assert_eq!(value, state_prompt());
    let state = NdArray::from_value(map_get(&value, "observation/state").unwrap())
        .unwrap()
        .unwrap();
    assert_eq!(state.dtype, "<f4");
    assert_eq!(state.shape, vec![2]);
    assert_eq!(state.to_f32().unwrap(), vec![0.5, -1.0]);
    assert_eq!(map_get(&value, "prompt").unwrap().as_str(), Some("hi"));
    assert!(NdArray::from_value(map_get(&value, "prompt").unwrap()).is_none());
}

#[test]
fn empty_map_is_one_byte() {
    assert_eq!(pack(&Value::Map(vec![])), vec![0x80]);
    assert_eq!(unpack(&[0x80]).unwrap(), Value::Map(vec![]));
}

#[test]
fn numpy_bool_scalar_round_trips() {
    // np.bool_(True): 83 c4 0d "__npgeneric__" c3 c4 04 "data" c3 c4 05 "dtype" a3 "|b1"
    let mut bytes = vec![0x83, 0xc4, 0x0d];
    bytes.extend(b"__npgeneric__");
    bytes.extend([0xc3, 0xc4, 0x04]);
    bytes.extend(b"data");
    bytes.extend([0xc3, 0xc4, 0x05]);
    bytes.extend(b"dtype");
    bytes.push(0xa3);
    bytes.extend(b"|b1");
    let value = unpack(&bytes).unwrap();
    let scalar = NpScalar::from_value(&value).unwrap().unwrap();
    assert_eq!(scalar.dtype, "|b1");
    assert_eq!(scalar.value, Value::Boolean(true));
    assert!(NdArray::from_value(&value).is_none());
    assert_eq!(pack(&scalar.to_value()), bytes);
}

#[test]
fn floats_are_float64_on_the_wire() {
    assert_eq!(pack(&Value::F64(0.5)), hex("cb3fe0000000000000"));
}

#[test]
fn trailing_bytes_are_refused() {
    let err = unpack(&[0x80, 0x80]).unwrap_err();
    assert_eq!(err, CodecError::TrailingBytes { used: 1, total: 2 });
    assert!(err.to_string().contains("expected exactly one value"));
}

#[test]
fn truncated_bytes_are_refused() {
    let bytes = hex(STATE_PROMPT);
    assert!(matches!(
        unpack(&bytes[..bytes.len() - 1]),
        Err(CodecError::Msgpack { .. })
    ));
}

#[test]
fn str_keys_and_bin_dtype_are_accepted() {
    let value = Value::Map(vec![
        (Value::from("__ndarray__"), Value::Boolean(true)),
        (Value::from("data"), Value::Binary(vec![1, 2, 3])),
        (Value::from("dtype"), Value::Binary(b"|u1".to_vec())),
        (Value::from("shape"), Value::Array(vec![Value::from(3)])),
    ]);
    let array = NdArray::from_value(&value).unwrap().unwrap();
    assert_eq!(array.to_u8().unwrap(), &[1, 2, 3]);
}

#[test]
fn f8_arrays_convert_to_f32() {
    let data = [0.25f64, -2.0]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let array = NdArray::new("<f8", vec![1, 2], data).unwrap();
    assert_eq!(array.to_f32().unwrap(), vec![0.25, -2.0]);
}

#[test]
fn wrong_data_length_is_refused() {
    let err = NdArray::from_f32(vec![3], &[1.0, 2.0]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "the array data holds 8 bytes where shape [3] of dtype \"<f4\" needs 12"
    );
    let malformed = NdArray {
        dtype: "<f4".into(),
        shape: vec![2],
        data: vec![0; 4],
    };
    assert!(matches!(
        malformed.to_f32(),
        Err(CodecError::DataLength { .. })
    ));
}

#[test]
fn other_dtypes_are_refused_by_to_f32() {
    let array = NdArray::from_u8(vec![2], vec![1, 2]).unwrap();
    assert_eq!(
        array.to_f32().unwrap_err().to_string(),
        "the array has dtype \"|u1\" where \"<f4\" or \"<f8\" was expected"
    );
}

#[test]
fn unicode_itemsize_counts_code_points() {
    let array = NdArray::new("<U4", vec![1], vec![0; 16]).unwrap();
    assert_eq!(array.itemsize().unwrap(), 16);
    assert!(matches!(
        NdArray::new("<q9", vec![1], vec![0; 9]),
        Err(CodecError::UnknownDtype { .. })
    ));
}

#[test]
fn malformed_ndarray_map_names_the_field() {
    let value = Value::Map(vec![
        (Value::Binary(b"__ndarray__".to_vec()), Value::Boolean(true)),
        (Value::Binary(b"data".to_vec()), Value::Binary(vec![])),
        (Value::Binary(b"dtype".to_vec()), Value::from("<f4")),
    ]);
    let err = NdArray::from_value(&value).unwrap().unwrap_err();
    assert_eq!(
        err.to_string(),
        "the __ndarray__ map's \"shape\" field is missing or is not an array of non-negative integers"
    );
}

#[test]
fn zero_d_array_has_empty_shape() {
    let array = NdArray::from_f32(vec![], &[3.0]).unwrap();
    let value = unpack(&pack(&array.to_value())).unwrap();
    let back = NdArray::from_value(&value).unwrap().unwrap();
    assert_eq!(back, array);
    assert_eq!(back.len(), 1);
}
