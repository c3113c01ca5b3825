//! TOML parse errors as one line naming the line and the field.
//!
//! The parser's span is not always where a person would look: an unclosed
//! array is reported at the next line's first token, a duplicate table at its
//! header, a wrong element inside a multi-line array (a waypoint with two
//! numbers) at the element. These are mapped back to the field they belong to.

use super::ScenarioError;

/// Whether `line` (trimmed) is a table header `[a.b]` / `[[a]]` rather than an
/// array element such as a waypoint line `[2.6, ...`.
fn is_header(line: &str) -> bool {
    line.starts_with('[')
        && line
            .chars()
            .nth(1)
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '[')
}

/// The key of a `key = value` line, if the line is one.
fn key_of(line: &str) -> Option<&str> {
    let key = line.split_once('=')?.0.trim();
    let ok = !key.is_empty()
        && key
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '.');
    ok.then_some(key)
}

/// The table of the nearest header above byte `line_start`.
fn table_above(text: &str, line_start: usize) -> Option<String> {
    text[..line_start]
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| is_header(l))
        .map(|h| h.trim_matches(|c| c == '[' || c == ']').trim().to_string())
}

/// The key a multi-line array element on the line at `line_start` belongs to,
/// with the element's index when each element has its own line
/// (`waypoints[2]`).
fn array_key_above(text: &str, line_start: usize) -> Option<String> {
    let mut elements = 0;
    for l in text[..line_start].lines().rev().map(str::trim) {
        if is_header(l) {
            return None;
        }
        if let Some(key) = key_of(l) {
            let value = l.split_once('=').map(|(_, v)| v.trim()).unwrap_or("");
            return Some(if value == "[" {
                format!("{key}[{elements}]")
            } else {
                key.to_string()
            });
        }
        if l.starts_with('[') {
            elements += 1;
        }
    }
    None
}

/// The dotted field name (`trajectory.laps`) of the line holding byte
/// `offset`: its key (or the array it is an element of, or the header it is)
/// and the nearest table header above it.
pub(super) fn field_at(text: &str, offset: usize) -> Option<String> {
    let line_start = text[..offset].rfind('\n').map(|i| i + 1).unwrap_or(0);
    let line = text[line_start..].lines().next()?.trim();
    if is_header(line) {
        return Some(
            line.trim_matches(|c| c == '[' || c == ']')
                .trim()
                .to_string(),
        );
    }
    let key = match key_of(line) {
        Some(k) => k.to_string(),
        None => array_key_above(text, line_start)?,
    };
    Some(match table_above(text, line_start) {
        Some(t) => format!("{t}.{key}"),
        None => key,
    })
}

/// Where the error really is: a missing `,` or `]` is reported at the next
/// token, which may be on a later line; the fault is at the end of the last
/// text before it.
fn fault_offset(text: &str, start: usize, message: &str) -> usize {
    let unclosed = message.contains("missing comma")
        || message.contains("unclosed")
        || message.contains("expected `]`")
        || message.contains("expected `,`");
    if !unclosed {
        return start;
    }
    let before = text[..start].trim_end();
    // Skip back over a comment on the previous line.
    let last_line_start = before.rfind('\n').map(|i| i + 1).unwrap_or(0);
    if before.len() < start && !before[last_line_start..].trim_start().starts_with('#') {
        before.len().saturating_sub(1).max(last_line_start)
    } else {
        start
    }
}

/// The one-line error for a TOML parse or schema error in `text`.
pub(super) fn parse_error(text: &str, origin: &str, e: &toml::de::Error) -> ScenarioError {
    let raw = e.message().replace('\n', " ").trim().to_string();
    let start = e
        .span()
        .map(|s| fault_offset(text, s.start.min(text.len()), &raw));
    let line = start
        .map(|s| text[..s].matches('\n').count() + 1)
        .unwrap_or(0);
    let mut message = raw;
    if message == "duplicate key"
        && let Some(s) = start
        && let Some(field) = field_at(text, s)
    {
        let line_start = text[..s].rfind('\n').map(|i| i + 1).unwrap_or(0);
        let l = text[line_start..].lines().next().unwrap_or("").trim();
        if is_header(l) {
            message = format!("duplicate table `{l}`");
        } else {
            message = format!("duplicate key `{field}`");
        }
    }
    let message = match start.and_then(|s| field_at(text, s)) {
        Some(field) if !message.contains(&format!("{field}:")) => format!("{field}: {message}"),
        _ => message,
    };
    ScenarioError::Parse {
        path: origin.to_string(),
        line,
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        let e = toml::from_str::<toml::Value>(text).unwrap_err();
        parse_error(text, "x.toml", &e).to_string()
    }

    #[test]
    fn unclosed_array_points_at_its_own_line() {
        let e = err("[t]\na = [1.0, 2.0\nb = 3\n");
        assert!(e.starts_with("x.toml:2: t.a:"), "{e}");
    }

    #[test]
    fn duplicate_table_is_named() {
        let e = err("[imu]\nrate_hz = 1.0\n\n[imu]\nrate_hz = 2.0\n");
        assert!(e.contains("imu") && e.contains("duplicate"), "{e}");
        assert!(e.starts_with("x.toml:4:"), "{e}");
    }

    #[test]
    fn element_of_a_multiline_array_is_named() {
        let text = "[t]\nwaypoints = [\n    [1.0, 2.0, 3.0],\n    [1.0, 2.0,, 3.0],\n]\n";
        let e = err(text);
        assert!(e.contains("t.waypoints[1]"), "{e}");
    }
}
