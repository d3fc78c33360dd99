//! Shared by the "parsers survive any bytes" property tests (included with
//! `#[path]`): valid JSON of the wrong shape, made from a valid example by
//! replacing a value anywhere in it with a value of another type, removing a
//! key, or adding one.
#![allow(dead_code)]

use proptest::prelude::*;
use serde_json::{json, Value};

/// Values that trip parsers: wrong types, huge and negative numbers,
/// strings that look like paths or numbers, nesting.
pub fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        Just(json!(0)),
        Just(json!(-1)),
        Just(json!(u64::MAX)),
        Just(json!(i64::MIN)),
        Just(json!(4_294_967_296u64)),
        Just(json!(1e308)),
        Just(json!(-0.5)),
        any::<i64>().prop_map(|i| json!(i)),
        any::<f64>()
            .prop_filter("finite", |f| f.is_finite())
            .prop_map(|f| json!(f)),
        Just(json!("")),
        Just(json!("../../etc/passwd")),
        Just(json!("/abs")),
        Just(json!("1")),
        ".{0,12}".prop_map(Value::String),
    ];
    leaf.prop_recursive(3, 16, 4, |inner| {
        prop_oneof![
            proptest::collection::vec(inner.clone(), 0..4).prop_map(Value::Array),
            proptest::collection::btree_map("[a-z_]{0,8}", inner, 0..4)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// The number of values in `v` (itself included).
fn count(v: &Value) -> usize {
    1 + match v {
        Value::Array(a) => a.iter().map(count).sum(),
        Value::Object(o) => o.values().map(count).sum(),
        _ => 0,
    }
}

/// A pointer to the `pick`-th value of `v` in pre-order.
fn nth(v: &mut Value, mut pick: usize) -> Option<&mut Value> {
    fn walk<'a>(v: &'a mut Value, pick: &mut usize) -> Option<&'a mut Value> {
        if *pick == 0 {
            return Some(v);
        }
        *pick -= 1;
        match v {
            Value::Array(a) => a.iter_mut().find_map(|c| walk_checked(c, pick)),
            Value::Object(o) => o.values_mut().find_map(|c| walk_checked(c, pick)),
            _ => None,
        }
    }
    fn walk_checked<'a>(v: &'a mut Value, pick: &mut usize) -> Option<&'a mut Value> {
        let n = count(v);
        if *pick >= n {
            *pick -= n;
            None
        } else {
            walk(v, pick)
        }
    }
    walk(v, &mut pick)
}

/// `valid` with one change: a value anywhere replaced, an object's key
/// removed, or a key added.
pub fn wrong_shape(valid: Value) -> impl Strategy<Value = Value> {
    (0..3u8, any::<usize>(), json_value(), "[a-z_]{1,8}").prop_map(
        move |(kind, pick, with, key)| {
            let mut v = valid.clone();
            let n = count(&v);
            let target = nth(&mut v, pick % n).expect("pick < count");
            match (kind, target) {
                (1, Value::Object(o)) if !o.is_empty() => {
                    let k = o.keys().nth(pick % o.len()).cloned().expect("non-empty");
                    o.remove(&k);
                }
                (2, Value::Object(o)) => {
                    o.insert(key, with);
                }
                (_, t) => *t = with,
            }
            v
        },
    )
}

/// Several [`wrong_shape`] changes at once, serialised.
pub fn wrong_json(valid: Value) -> impl Strategy<Value = Vec<u8>> {
    let once = wrong_shape(valid.clone());
    let twice = wrong_shape(valid).prop_flat_map(wrong_shape);
    prop_oneof![once, twice].prop_map(|v| serde_json::to_vec(&v).expect("a value serialises"))
}
