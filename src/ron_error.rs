//! One wording for RON syntax and type errors across the artifact readers (models, Θ files,
//! run configurations, pilot protocols): `line:col: what the reader said`, and, where the
//! position is inside a `field: value` pair, which field and what value, since the RON reader
//! names neither for a value of the wrong type ("6:13: Expected float").

use ron::error::SpannedError;

/// A RON artifact that does not parse: where, and what the reader said (with the field and
/// value, as [`describe`] words it).
#[derive(Debug, Clone, thiserror::Error)]
#[error("{line}:{col}: {message}")]
pub struct RonError {
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub col: usize,
    /// The reader's message, with ` (field `name`, got `value`)` where [`describe`] adds it.
    pub message: String,
    /// The reader's error, without its span (the position is `line`, `col`; boxed: it is
    /// large, and errors travel in `Result`s).
    #[source]
    pub source: Box<ron::error::Error>,
}

impl RonError {
    /// The error `e` of reading `text`.
    pub fn new(text: &str, e: SpannedError) -> Self {
        let full = describe(text, &e);
        let (line, col) = (e.span.end.line, e.span.end.col);
        let prefix = format!("{line}:{col}: ");
        RonError {
            line,
            col,
            message: full.strip_prefix(&prefix).unwrap_or(&full).to_string(),
            source: Box::new(e.code),
        }
    }
}

/// `line:col: message`, plus ` (field `name`, got `value`)` for a value of the wrong type whose
/// line has a field before the error's column.
pub fn describe(text: &str, e: &SpannedError) -> String {
    let (line, col) = (e.span.end.line, e.span.end.col);
    let message = e.code.to_string();
    let base = format!("{line}:{col}: {message}");
    // A file cut short: ron 0.12 reports what it expected next ("Expected comma" inside a cut
    // list) where 0.8 said "Unexpected end of RON"; say that the text ends there.
    if !message.starts_with("Unexpected end") && rest_is_blank(text, line, col) {
        return format!("{base}, at the end of the text (is the file cut short?)");
    }
    // Only for a value of the wrong type or out of its type's range (ron 0.12 says "Integer is
    // out of bounds" for `-3` where a `u32` is expected, at the end of the value): the other
    // messages name the field or concern the syntax around it.
    let wrong_value = message.starts_with("Expected") || message.ends_with("out of bounds");
    if !wrong_value || message.contains("field") {
        return base;
    }
    match field_at(text, line, col) {
        Some((field, value)) if !value.is_empty() => {
            format!("{base} (field `{field}`, got `{value}`)")
        }
        _ => base,
    }
}

/// Nothing but white space follows (1-based) `line`, `col`.
fn rest_is_blank(text: &str, line: usize, col: usize) -> bool {
    let mut lines = text.lines().skip(line.saturating_sub(1));
    let Some(l) = lines.next() else {
        return true;
    };
    let at = l
        .char_indices()
        .nth(col.saturating_sub(1))
        .map_or(l.len(), |(i, _)| i);
    l[at..].trim().is_empty() && lines.all(|l| l.trim().is_empty())
}

/// The field whose value is at (1-based) `line`, `col`, and the value's text there.
fn field_at(text: &str, line: usize, col: usize) -> Option<(String, String)> {
    let l = text.lines().nth(line.checked_sub(1)?)?;
    // Columns count characters; the field is the identifier before the last `:` before it.
    let at = l
        .char_indices()
        .nth(col.saturating_sub(1))
        .map_or(l.len(), |(i, _)| i);
    let (before, after) = l.split_at(at);
    let colon = before.rfind(':')?;
    let name: String = before[..colon]
        .trim_end()
        .chars()
        .rev()
        .take_while(|c| c.is_alphanumeric() || *c == '_')
        .collect::<Vec<_>>()
        .into_iter()
        .rev()
        .collect();
    if name.is_empty() || name.chars().next().is_some_and(|c| c.is_ascii_digit()) {
        return None;
    }
    let value: String = before[colon + 1..]
        .trim_start()
        .chars()
        .chain(after.chars())
        .take_while(|c| !matches!(c, ',' | ')' | ']' | '}'))
        .collect();
    let value = value.split("//").next().unwrap_or("").trim().to_string();
    Some((name, value))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn error(text: &str) -> String {
        #[derive(Debug, serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        #[allow(dead_code)]
        struct T {
            period_s: f64,
            n: u32,
        }
        describe(text, &ron::from_str::<T>(text).unwrap_err())
    }

    #[test]
    fn a_value_of_the_wrong_type_names_its_field_and_value() {
        assert_eq!(
            error("(\n  period_s: \"fast\", // s\n  n: 1,\n)"),
            "2:13: Expected float (field `period_s`, got `\"fast\"`)"
        );
        assert_eq!(
            error("(period_s: 1.0, n: -3)"),
            "1:22: Integer is out of bounds (field `n`, got `-3`)"
        );
    }

    #[test]
    fn messages_that_name_a_field_or_have_none_are_left_alone() {
        let e = error("(period_s: 1.0, n: 1, m: 2)");
        assert!(e.starts_with("1:24: Unexpected field named `m`"), "{e}");
        assert_eq!(error("(period_s: 1.0,"), "1:16: Unexpected end of RON");
        // A list cut short (ron 0.12 expects a comma there).
        #[derive(Debug, serde::Deserialize)]
        #[allow(dead_code)]
        struct L {
            v: Vec<f64>,
        }
        let text = "(\n  v: [1.0, 2.0";
        let e = describe(text, &ron::from_str::<L>(text).unwrap_err());
        assert!(e.starts_with("2:"), "{e}");
        assert!(
            e.ends_with(", at the end of the text (is the file cut short?)"),
            "{e}"
        );
    }
}
