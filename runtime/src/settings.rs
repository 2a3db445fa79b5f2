//! Settings files: a TOML file laid over a type's defaults key by key, with errors that name
//! the file, the line and the key.
//!
//! A member's settings file (the servo's parameters, the learner's settings) holds any subset
//! of the settings' keys; the rest keep their defaults. [`overlay`] refuses what it cannot
//! lay over: a syntax error, a key the settings lack, a value of the wrong type.
//! [`overlay_checked`] runs an application's own range checks after, and puts a refusal at the
//! line of the key that causes it.

use serde::{de::DeserializeOwned, Serialize};
use serde_json::Value;

/// A settings file that cannot be laid over the defaults.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{file}{}{}: {message}", line.map_or(String::new(), |l| format!(":{l}")), key.as_ref().map_or(String::new(), |k| format!(": `{k}`")))]
pub struct SettingsError {
    /// The file (or what the text came from).
    pub file: String,
    /// The 1-based line of the offending key, when there is one.
    pub line: Option<usize>,
    /// The offending key's dotted path (`ac.alpha_actor`), when there is one.
    pub key: Option<String>,
    /// What is wrong.
    pub message: String,
}

/// Whether `text` has `word` as a whole word (its neighbours not `[A-Za-z0-9_]`).
fn mentions(text: &str, word: &str) -> bool {
    let ident = |c: char| c.is_ascii_alphanumeric() || c == '_';
    text.match_indices(word).any(|(i, _)| {
        let before = text[..i].chars().next_back();
        let after = text[i + word.len()..].chars().next();
        !before.is_some_and(ident) && !after.is_some_and(ident)
    })
}

/// `defaults` with the keys of the TOML text `src` (from `file`, named in errors) put over
/// them: tables merge key by key, any other value replaces the default.
pub fn overlay<T: Serialize + DeserializeOwned>(
    defaults: &T,
    src: &str,
    file: &str,
) -> Result<T, SettingsError> {
    let error = |line, key: Option<String>, message: String| SettingsError {
        file: file.to_string(),
        line,
        key,
        message,
    };
    let over: toml::Table = toml::from_str(src).map_err(|e| {
        let line = e
            .span()
            .map(|s| src[..s.start.min(src.len())].matches('\n').count() + 1);
        error(line, None, e.message().to_string())
    })?;
    let over = serde_json::to_value(over).map_err(|e| error(None, None, e.to_string()))?;
    let base = serde_json::to_value(defaults).map_err(|e| error(None, None, e.to_string()))?;
    let lines = key_lines(src);
    let line_of = |path: &str| lines.iter().find(|(p, _)| p == path).map(|(_, l)| *l);
    // TOML's nan and inf have no JSON form: they arrive as nulls.
    if let Some((path, line)) = lines
        .iter()
        .find(|(p, _)| lookup(&over, p).is_some_and(has_null))
    {
        return Err(error(
            Some(*line),
            Some(path.clone()),
            "not a finite number".into(),
        ));
    }
    let mut merged = base.clone();
    if let Err(path) = merge(&mut merged, &over, "") {
        return Err(error(
            line_of(&path),
            Some(path.clone()),
            "unknown setting".into(),
        ));
    }
    match serde_json::from_value::<T>(merged) {
        Ok(t) => Ok(t),
        Err(e) => {
            // The first key of the file that, alone over the defaults, is refused.
            for (path, line) in &lines {
                if alone(&base, &over, path)
                    .is_some_and(|one| serde_json::from_value::<T>(one).is_err())
                {
                    return Err(error(Some(*line), Some(path.clone()), e.to_string()));
                }
            }
            Err(error(None, None, e.to_string()))
        }
    }
}

/// [`overlay`], then `check` on the result: a refusal names the key of the file that causes it,
/// one the message mentions and which, alone over the defaults, `check` refuses too (no line
/// where no single key does).
pub fn overlay_checked<T, E>(
    defaults: &T,
    src: &str,
    file: &str,
    check: impl Fn(&T) -> Result<(), E>,
) -> Result<T, SettingsError>
where
    T: Serialize + DeserializeOwned,
    E: std::fmt::Display,
{
    let t = overlay(defaults, src, file)?;
    let Err(e) = check(&t) else {
        return Ok(t);
    };
    let message = e.to_string();
    let over: Option<Value> = toml::from_str::<toml::Table>(src)
        .ok()
        .and_then(|t| serde_json::to_value(t).ok());
    let base = serde_json::to_value(defaults).ok();
    let alone_refused = |path: &str| -> bool {
        let (Some(over), Some(base)) = (over.as_ref(), base.as_ref()) else {
            return false;
        };
        alone(base, over, path)
            .and_then(|one| serde_json::from_value::<T>(one).ok())
            .is_some_and(|t| check(&t).is_err())
    };
    let at = key_lines(src).into_iter().find(|(path, _)| {
        let name = path.rsplit('.').next().unwrap_or(path);
        mentions(&message, name) && alone_refused(path)
    });
    Err(SettingsError {
        file: file.to_string(),
        line: at.as_ref().map(|(_, l)| *l),
        key: at.map(|(p, _)| p),
        message,
    })
}

/// Merges `over` into `base`; the dotted path of a key `base` lacks is the error.
fn merge(base: &mut Value, over: &Value, path: &str) -> Result<(), String> {
    match (base, over) {
        (Value::Object(b), Value::Object(o)) => {
            for (k, v) in o {
                let p = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                merge(b.get_mut(k).ok_or_else(|| p.clone())?, v, &p)?;
            }
            Ok(())
        }
        (b, o) => {
            *b = o.clone();
            Ok(())
        }
    }
}

/// Whether `v` is or holds a null (TOML's nan or inf, turned to JSON).
fn has_null(v: &Value) -> bool {
    match v {
        Value::Null => true,
        Value::Array(a) => a.iter().any(has_null),
        Value::Object(o) => o.values().any(has_null),
        _ => false,
    }
}

/// `base` with only the value at dotted `path` of `over` put over it; `None` when `over` has
/// no such value or `base` no such place.
fn alone(base: &Value, over: &Value, path: &str) -> Option<Value> {
    let mut one = base.clone();
    set(&mut one, path, lookup(over, path)?.clone()).ok()?;
    Some(one)
}

/// The value at dotted `path` in `v`.
fn lookup<'a>(v: &'a Value, path: &str) -> Option<&'a Value> {
    path.split('.').try_fold(v, |v, k| v.get(k))
}

/// Sets the value at dotted `path` in `v`, whose parents exist.
fn set(v: &mut Value, path: &str, value: Value) -> Result<(), ()> {
    let mut at = v;
    for k in path.split('.') {
        at = at.get_mut(k).ok_or(())?;
    }
    *at = value;
    Ok(())
}

/// Every `key = value` line of TOML text `src` as (dotted path under its `[table]` header,
/// 1-based line), in file order. Dotted keys (`ac.gamma = 0.9`) count; quoted keys and
/// inline tables are read as their first segment.
pub fn key_lines(src: &str) -> Vec<(String, usize)> {
    let mut table = String::new();
    let mut out = Vec::new();
    for (i, line) in src.lines().enumerate() {
        let l = line.trim();
        if l.starts_with('#') || l.is_empty() {
            continue;
        }
        if let Some(h) = l.strip_prefix('[') {
            let h = h.trim_start_matches('[');
            if let Some(end) = h.find(']') {
                table = h[..end]
                    .split('.')
                    .map(str::trim)
                    .collect::<Vec<_>>()
                    .join(".");
            }
            continue;
        }
        let Some(eq) = l.find('=') else { continue };
        let key: String = l[..eq]
            .split('.')
            .map(|k| k.trim().trim_matches('"'))
            .collect::<Vec<_>>()
            .join(".");
        if key.is_empty() {
            continue;
        }
        let path = if table.is_empty() {
            key
        } else {
            format!("{table}.{key}")
        };
        out.push((path, i + 1));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
    struct Inner {
        gamma: f64,
        clip: Option<f64>,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
    struct S {
        rate: f64,
        count: u32,
        inner: Inner,
    }

    fn defaults() -> S {
        S {
            rate: 1.5,
            count: 3,
            inner: Inner {
                gamma: 0.9,
                clip: None,
            },
        }
    }

    #[test]
    fn keys_left_out_keep_their_defaults_and_tables_merge_key_by_key() {
        let s = overlay(&defaults(), "count = 7\n[inner]\nclip = 2\n", "f.toml").unwrap();
        assert_eq!(s.count, 7);
        assert_eq!(s.rate, 1.5);
        assert_eq!(s.inner.gamma, 0.9);
        assert_eq!(s.inner.clip, Some(2.0));
        assert_eq!(overlay(&defaults(), "", "f.toml").unwrap(), defaults());
    }

    #[test]
    fn a_bad_file_names_its_line_and_key() {
        let e = overlay(&defaults(), "count = 7\n\n[inner]\ngama = 1.0\n", "f.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (Some(4), Some("inner.gama")));
        assert_eq!(e.to_string(), "f.toml:4: `inner.gama`: unknown setting");
        let e = overlay(&defaults(), "rate = 2.0\ncount = \"many\"\n", "f.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (Some(2), Some("count")));
        assert!(
            e.to_string().starts_with("f.toml:2: `count`: invalid type"),
            "{e}"
        );
        let e = overlay(&defaults(), "count = -1\n", "f.toml").unwrap_err();
        assert_eq!(e.line, Some(1), "{e}");
        let e = overlay(&defaults(), "rate = 1.0\nthis is = = not toml\n", "f.toml").unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        let e = overlay(&defaults(), "count = 1\n[inner]\ngamma = inf\n", "f.toml").unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.toml:3: `inner.gamma`: not a finite number"
        );
        let e = overlay(&defaults(), "rate = nan\n", "f.toml").unwrap_err();
        assert_eq!((e.line, e.key.as_deref()), (Some(1), Some("rate")), "{e}");
        assert!(e.to_string().ends_with("not a finite number"), "{e}");
    }

    #[test]
    fn an_application_error_is_put_at_the_key_that_causes_it() {
        let check = |s: &S| {
            if s.rate > 0.0 && s.inner.gamma <= 1.0 {
                Ok(())
            } else {
                Err("rate must be positive and gamma at most 1")
            }
        };
        // `rate` is mentioned and set, but valid: the line is gamma's.
        let src = "rate = 2.0\n[inner]\ngamma = 1.5\n";
        let e = overlay_checked(&defaults(), src, "f.toml", check).unwrap_err();
        assert_eq!(
            e.to_string(),
            "f.toml:3: `inner.gamma`: rate must be positive and gamma at most 1"
        );
        assert!(overlay_checked(&defaults(), "rate = 2.0\n", "f.toml", check).is_ok());
        // A name inside another word is not a mention; no key alone: no line.
        let e = overlay_checked(&defaults(), "count = 2\n", "f.toml", |s: &S| {
            if s.count == 2 {
                Err("the sampling_count is off")
            } else {
                Ok(())
            }
        })
        .unwrap_err();
        assert_eq!(e.to_string(), "f.toml: the sampling_count is off");
    }

    #[test]
    fn key_lines_reads_tables_and_dotted_keys() {
        let src = "# c\na = 1\n[t]\nb.c = 2\n\n[[arr]]\nd = 3\n";
        assert_eq!(
            key_lines(src),
            vec![("a".into(), 2), ("t.b.c".into(), 4), ("arr.d".into(), 7)]
        );
    }
}
