//! Editing a scene's JSON tree: partial files merged onto a base, and dotted `key=value`
//! overrides.

use crate::SimError;

/// Merges `patch` onto `base`: objects merge key by key (recursively), everything else
/// (numbers, strings, arrays) replaces. This is how a partial scene file is laid over a preset.
pub fn merge_json(base: &mut serde_json::Value, patch: serde_json::Value) {
    match (base, patch) {
        (serde_json::Value::Object(b), serde_json::Value::Object(p)) => {
            for (k, v) in p {
                match b.get_mut(&k) {
                    Some(slot) => merge_json(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

/// Applies one `dotted.key=value` override to a scene tree.
pub(super) fn apply_override(tree: &mut serde_json::Value, item: &str) -> Result<(), SimError> {
    let (key, raw) = item.split_once('=').ok_or_else(|| SimError::Override {
        key: item.to_string(),
        message: "expected key=value, e.g. camera.elevation_deg=45".into(),
    })?;
    let key = key.trim();
    let raw = raw.trim();
    let parsed: serde_json::Value =
        serde_json::from_str(raw).unwrap_or_else(|_| serde_json::Value::String(raw.to_string()));
    let value = parsed;
    let err = |message: String| SimError::Override {
        key: key.to_string(),
        message,
    };
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(err("empty part in the dotted key".into()));
    }
    let mut node = tree;
    for (depth, part) in parts.iter().enumerate() {
        let last = depth + 1 == parts.len();
        let here = parts[..depth].join(".");
        node = match node {
            serde_json::Value::Object(map) => {
                if !map.contains_key(*part) {
                    let mut known: Vec<&String> = map.keys().collect();
                    known.sort();
                    let known: Vec<&str> = known.iter().map(|s| s.as_str()).collect();
                    return Err(err(format!(
                        "no parameter `{part}`{}; it has: {}",
                        if here.is_empty() {
                            String::new()
                        } else {
                            format!(" in `{here}`")
                        },
                        known.join(", ")
                    )));
                }
                map.get_mut(*part).expect("checked")
            }
            serde_json::Value::Array(items) => {
                let idx: usize = part.parse().map_err(|_| {
                    err(format!(
                        "`{here}` is a list; index it by number, not `{part}`"
                    ))
                })?;
                if idx == items.len() {
                    // Appending copies the last element so the new one is complete.
                    let template = items.last().cloned().ok_or_else(|| {
                        err(format!("`{here}` is empty; give the whole list instead"))
                    })?;
                    items.push(template);
                } else if idx > items.len() {
                    return Err(err(format!(
                        "`{here}` has {} elements; index {idx} is past its end",
                        items.len()
                    )));
                }
                &mut items[idx]
            }
            _ => {
                return Err(err(format!(
                    "`{here}` is a value, not a group of parameters"
                )))
            }
        };
        if last {
            let kind = |v: &serde_json::Value| match v {
                serde_json::Value::Null => "nothing",
                serde_json::Value::Bool(_) => "true or false",
                serde_json::Value::Number(_) => "a number",
                serde_json::Value::String(_) => "text",
                serde_json::Value::Array(_) => "a list [..]",
                serde_json::Value::Object(_) => "a group {..}",
            };
            // Text parameters take the raw text even when it looks like a number ("name=2024").
            let value = if node.is_string() {
                serde_json::Value::String(raw.to_string())
            } else {
                value
            };
            if !node.is_null() && kind(node) != kind(&value) {
                return Err(err(format!(
                    "expects {} (now {node}), not `{raw}`",
                    kind(node)
                )));
            }
            *node = value;
            return Ok(());
        }
    }
    Ok(())
}
