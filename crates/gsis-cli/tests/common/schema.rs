//! A validator for the part of JSON Schema (draft 2020-12) that docs/summary.schema.json
//! uses: `type` (one or a list), `properties`, `required`, `additionalProperties` (a boolean
//! or a schema), `items`, `minItems`, `maxItems`, `enum`, `minimum`, `maximum`,
//! `exclusiveMinimum`, `exclusiveMaximum`, `minLength`, `oneOf`, `$ref` to `#/$defs/...`, and
//! `format: date-time` (RFC 3339). Any other keyword in the schema is an error, so the schema
//! cannot silently ask for a check this validator does not make.

use serde_json::Value;

const KNOWN: &[&str] = &[
    "$schema",
    "$id",
    "$defs",
    "title",
    "description",
    "type",
    "properties",
    "required",
    "additionalProperties",
    "items",
    "minItems",
    "maxItems",
    "enum",
    "minimum",
    "maximum",
    "exclusiveMinimum",
    "exclusiveMaximum",
    "minLength",
    "oneOf",
    "$ref",
    "format",
];

/// Every way `value` breaks `schema` (empty: valid), each naming the JSON pointer.
pub fn validate(root: &Value, value: &Value) -> Vec<String> {
    let mut errors = Vec::new();
    check(root, root, value, "", &mut errors);
    errors
}

fn type_ok(t: &str, v: &Value) -> bool {
    match t {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64() || v.as_f64().is_some_and(|x| x.fract() == 0.0),
        other => panic!("schema: unknown type {other}"),
    }
}

/// RFC 3339 date-time: `YYYY-MM-DDTHH:MM:SS[.frac](Z|±HH:MM)`.
pub fn is_rfc3339(s: &str) -> bool {
    let b = s.as_bytes();
    let digits = |r: std::ops::Range<usize>| r.clone().all(|i| b.get(i).is_some_and(u8::is_ascii_digit));
    if b.len() < 20 || !digits(0..4) || b[4] != b'-' || !digits(5..7) || b[7] != b'-' || !digits(8..10) {
        return false;
    }
    if !(b[10] == b'T' || b[10] == b't')
        || !digits(11..13)
        || b[13] != b':'
        || !digits(14..16)
        || b[16] != b':'
    {
        return false;
    }
    if !digits(17..19) {
        return false;
    }
    let num = |r: std::ops::Range<usize>| s[r].parse::<u32>().unwrap();
    if !(1..=12).contains(&num(5..7))
        || !(1..=31).contains(&num(8..10))
        || num(11..13) > 23
        || num(14..16) > 59
        || num(17..19) > 60
    {
        return false;
    }
    let mut i = 19;
    if b.get(i) == Some(&b'.') {
        i += 1;
        let start = i;
        while b.get(i).is_some_and(u8::is_ascii_digit) {
            i += 1;
        }
        if i == start {
            return false;
        }
    }
    match &s[i..] {
        "Z" | "z" => true,
        tz => {
            tz.len() == 6
                && (tz.starts_with('+') || tz.starts_with('-'))
                && digits(i + 1..i + 3)
                && &tz[3..4] == ":"
                && digits(i + 4..i + 6)
        }
    }
}

fn check(root: &Value, schema: &Value, v: &Value, at: &str, errors: &mut Vec<String>) {
    let Some(s) = schema.as_object() else {
        panic!("schema at {at}: not an object");
    };
    for k in s.keys() {
        assert!(KNOWN.contains(&k.as_str()), "schema keyword `{k}` is not checked by this validator");
    }
    let here = if at.is_empty() { "/" } else { at };
    if let Some(r) = s.get("$ref").and_then(Value::as_str) {
        let target = r
            .strip_prefix('#')
            .and_then(|p| root.pointer(p))
            .unwrap_or_else(|| panic!("schema: bad $ref {r}"));
        check(root, target, v, at, errors);
    }
    if let Some(t) = s.get("type") {
        let ok = match t {
            Value::String(t) => type_ok(t, v),
            Value::Array(ts) => ts.iter().any(|t| type_ok(t.as_str().unwrap(), v)),
            _ => panic!("schema: bad type at {at}"),
        };
        if !ok {
            errors.push(format!("{here}: {v} is not of type {t}"));
            return;
        }
    }
    if let Some(e) = s.get("enum").and_then(Value::as_array) {
        let same = |a: &Value| match (a.as_f64(), v.as_f64()) {
            (Some(x), Some(y)) => x == y,
            _ => a == v,
        };
        if !e.iter().any(same) {
            errors.push(format!("{here}: {v} is not one of {}", Value::Array(e.clone())));
        }
    }
    if let Some(x) = v.as_f64() {
        let bound = |k: &str| s.get(k).and_then(Value::as_f64);
        if bound("minimum").is_some_and(|m| x < m) {
            errors.push(format!("{here}: {x} < minimum {}", s["minimum"]));
        }
        if bound("maximum").is_some_and(|m| x > m) {
            errors.push(format!("{here}: {x} > maximum {}", s["maximum"]));
        }
        if bound("exclusiveMinimum").is_some_and(|m| x <= m) {
            errors.push(format!("{here}: {x} ≤ exclusive minimum {}", s["exclusiveMinimum"]));
        }
        if bound("exclusiveMaximum").is_some_and(|m| x >= m) {
            errors.push(format!("{here}: {x} ≥ exclusive maximum {}", s["exclusiveMaximum"]));
        }
    }
    if let Some(text) = v.as_str() {
        if s.get("minLength").and_then(Value::as_u64).is_some_and(|m| (text.chars().count() as u64) < m) {
            errors.push(format!("{here}: `{text}` is shorter than {}", s["minLength"]));
        }
        match s.get("format").and_then(Value::as_str) {
            Some("date-time") if !is_rfc3339(text) => {
                errors.push(format!("{here}: `{text}` is not an RFC 3339 date-time"))
            }
            Some("date-time") | None => {}
            Some(f) => panic!("schema: format {f} is not checked"),
        }
    }
    if let Some(alts) = s.get("oneOf").and_then(Value::as_array) {
        let passing = alts
            .iter()
            .filter(|alt| {
                let mut e = Vec::new();
                check(root, alt, v, at, &mut e);
                e.is_empty()
            })
            .count();
        if passing != 1 {
            errors.push(format!("{here}: {v} matches {passing} of the oneOf alternatives, not exactly one"));
        }
    }
    if let Some(a) = v.as_array() {
        if s.get("minItems").and_then(Value::as_u64).is_some_and(|m| (a.len() as u64) < m) {
            errors.push(format!("{here}: {} items, fewer than {}", a.len(), s["minItems"]));
        }
        if s.get("maxItems").and_then(Value::as_u64).is_some_and(|m| (a.len() as u64) > m) {
            errors.push(format!("{here}: {} items, more than {}", a.len(), s["maxItems"]));
        }
        if let Some(items) = s.get("items") {
            for (i, x) in a.iter().enumerate() {
                check(root, items, x, &format!("{at}/{i}"), errors);
            }
        }
    }
    if let Some(o) = v.as_object() {
        for r in s.get("required").and_then(Value::as_array).into_iter().flatten() {
            let r = r.as_str().unwrap();
            if !o.contains_key(r) {
                errors.push(format!("{here}: required key `{r}` is missing"));
            }
        }
        let props = s.get("properties").and_then(Value::as_object);
        for (k, x) in o {
            let p = format!("{at}/{k}");
            match props.and_then(|p| p.get(k)) {
                Some(sub) => check(root, sub, x, &p, errors),
                None => match s.get("additionalProperties") {
                    Some(Value::Bool(false)) => {
                        errors.push(format!("{p}: key not in the schema (undocumented)"))
                    }
                    Some(Value::Bool(true)) | None => {}
                    Some(sub) => check(root, sub, x, &p, errors),
                },
            }
        }
    }
}
