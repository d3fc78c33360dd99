//! Looking up a string key in a msgpack map.

use rmpv::Value;

/// The value under the key `key` of the map `map`, where the key may be
/// msgpack `str` or `bin`; `None` when `map` is not a map or lacks the key.
pub fn map_get<'a>(map: &'a Value, key: &str) -> Option<&'a Value> {
    map.as_map()?
        .iter()
        .find(|(k, _)| k.as_slice() == Some(key.as_bytes()))
        .map(|(_, v)| v)
}
