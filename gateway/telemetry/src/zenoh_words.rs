//! Zenoh's error text as a user should read it: Zenoh's errors end each cause with the source
//! file and line that raised it (`… (os error 98) at /root/.cargo/registry/src/…/tcp.rs:61.`),
//! and a configuration file's JSON error is the `Debug` form of serde's, in a `Json5Err(…)`
//! (`Message { msg: "unknown field …", location: Some(Location { line: 1, column: 102 }) }`).
//! Neither tells the user anything the words before it do not, so every Zenoh error that reaches
//! a message of ours goes through [`zenoh_words`] first.

/// `text` without the `at <path>.rs:<line>` locations, and with a serde `Message { … }` written
/// as its message and its line and column.
pub fn zenoh_words(error: impl std::fmt::Display) -> String {
    // the serde message first: a location inside its quoted text ends in `."`, not in a space
    let text = serde_message_as_words(&error.to_string());
    let text = without_source_locations(&text);
    let text = text.trim_end();
    let text = text.strip_suffix('.').unwrap_or(text);
    without_json5_wrapper(text)
}

/// `Json5Err(X)` → `X`, the bracket that closes it found by counting; text without a whole
/// wrapper is left as it is. Zenoh's wrapper around a configuration error says nothing more.
fn without_json5_wrapper(text: &str) -> String {
    const OPEN: &str = "Json5Err(";
    let Some(start) = text.find(OPEN) else { return text.to_string() };
    let inner_from = start + OPEN.len();
    let mut depth = 1usize;
    for (i, c) in text[inner_from..].char_indices() {
        match c {
            '(' => depth += 1,
            ')' => {
                depth -= 1;
                if depth == 0 {
                    let close = inner_from + i;
                    return format!("{}{}{}", &text[..start], &text[inner_from..close], &text[close + 1..]);
                }
            }
            _ => {}
        }
    }
    text.to_string()
}

/// Drops every ` at <path>.rs:<line>` (and the period after it).
fn without_source_locations(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(i) = rest.find(" at ") {
        let after = &rest[i + 4..];
        let end = after.find(|c: char| c.is_whitespace() || c == ']' || c == ')').unwrap_or(after.len());
        let token = &after[..end];
        if is_source_location(token.strip_suffix('.').unwrap_or(token)) {
            out.push_str(&rest[..i]);
            rest = &after[end..];
        } else {
            out.push_str(&rest[..i + 4]);
            rest = after;
        }
    }
    out.push_str(rest);
    out
}

/// `/some/path/file.rs:123`.
fn is_source_location(token: &str) -> bool {
    let Some((path, line)) = token.rsplit_once(':') else { return false };
    path.contains('/') && path.ends_with(".rs") && !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit())
}

/// `Message { msg: "M", location: Some(Location { line: L, column: C }) }` → `M (line L, column
/// C)`; `location: None` → `M`. Text that does not parse so is left as it is.
fn serde_message_as_words(text: &str) -> String {
    const OPEN: &str = "Message { msg: \"";
    let Some(start) = text.find(OPEN) else { return text.to_string() };
    let body = &text[start + OPEN.len()..];
    // the message is a Debug string: it ends at the first quote that is not escaped
    let mut msg = String::new();
    let mut chars = body.char_indices();
    let mut after_msg = None;
    while let Some((i, c)) = chars.next() {
        match c {
            '\\' => match chars.next() {
                Some((_, 'n')) => msg.push('\n'),
                Some((_, 't')) => msg.push('\t'),
                Some((_, 'r')) => msg.push('\r'),
                Some((_, escaped @ ('"' | '\\' | '\''))) => msg.push(escaped),
                // `\0`, `\u{…}`: not worth decoding here; the text stays as Zenoh wrote it
                _ => return text.to_string(),
            },
            '"' => {
                after_msg = Some(i + 1);
                break;
            }
            c => msg.push(c),
        }
    }
    let Some(after_msg) = after_msg else { return text.to_string() };
    let tail = &body[after_msg..];
    let number_after = |key: &str| -> Option<u64> {
        let from = tail.find(key)? + key.len();
        let digits: String = tail[from..].chars().take_while(char::is_ascii_digit).collect();
        digits.parse().ok()
    };
    let (words, end) = if let Some(rest) = tail.strip_prefix(", location: None }") {
        (msg, text.len() - rest.len())
    } else if tail.starts_with(", location: Some(Location {") {
        let Some(close) = tail.find("}) }") else { return text.to_string() };
        let (Some(line), Some(column)) = (number_after("line: "), number_after("column: ")) else {
            return text.to_string();
        };
        (format!("{msg} (line {line}, column {column})"), start + OPEN.len() + after_msg + close + 4)
    } else {
        return text.to_string();
    };
    format!("{}{words}{}", &text[..start], &text[end..])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Zenoh 1.10.2's error for a listener on a port that is taken, as the gateway printed it.
    #[test]
    fn source_locations_are_dropped_and_the_words_kept() {
        let zenoh = "Can not create a new TCP listener bound to tcp/127.0.0.1:7999: [127.0.0.1:7999: Address \
                     already in use (os error 98) at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/\
                     zenoh-link-commons-1.10.2/src/tcp.rs:61.] at /root/.cargo/registry/src/index.crates.io-\
                     1949cf8c6b5b557f/zenoh-link-tcp-1.10.2/src/unicast.rs:338.";
        assert_eq!(
            zenoh_words(zenoh),
            "Can not create a new TCP listener bound to tcp/127.0.0.1:7999: [127.0.0.1:7999: Address already in \
             use (os error 98)]"
        );
        assert_eq!(
            zenoh_words("invalid port value at /root/.cargo/registry/src/x/zenoh-link-commons-1.10.2/src/lib.rs:62."),
            "invalid port value"
        );
    }

    /// Zenoh 1.10.2's error for inserting the endpoint `garbage` into a configuration.
    #[test]
    fn a_location_inside_a_serde_message_is_dropped() {
        let zenoh = "Json5Err(Message { msg: \"Endpoints must be of the form <protocol>/<address>[?<metadata>]\
                     [#<config>]: garbage at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/\
                     zenoh-protocol-1.10.2/src/core/endpoint.rs:615.\", location: Some(Location { line: 1, column: \
                     2 }) }) at /root/.cargo/registry/src/index.crates.io-1949cf8c6b5b557f/zenoh-1.10.2/src/api/\
                     config.rs:86.";
        assert_eq!(
            zenoh_words(zenoh),
            "Endpoints must be of the form <protocol>/<address>[?<metadata>][#<config>]: garbage (line 1, column 2)"
        );
    }

    #[test]
    fn only_the_wrapper_s_own_bracket_and_one_period_go() {
        assert_eq!(zenoh_words("Json5Err(bad (x)) - caused by y (os error 2)"), "bad (x) - caused by y (os error 2)");
        assert_eq!(zenoh_words("Json5Err(never closed"), "Json5Err(never closed");
        assert_eq!(zenoh_words("and so on..."), "and so on..");
    }

    #[test]
    fn words_that_only_look_like_a_location_stay() {
        for text in ["listening at tcp/127.0.0.1:7447", "at home at 5", "a file at /etc/zenoh.json5:3", "stop at x.rs:"]
        {
            assert_eq!(zenoh_words(text), text);
        }
    }

    /// Zenoh 1.10.2's error for a configuration file with a key it does not know.
    #[test]
    fn a_serde_message_reads_as_its_message_and_position() {
        let zenoh = "/tmp/bad.json5: JSON error: Message { msg: \"unknown field `bogus`, expected one of `id`, \
                     `mode`\", location: Some(Location { line: 1, column: 102 }) } at /root/.cargo/registry/src/\
                     index.crates.io-1949cf8c6b5b557f/zenoh-config-1.10.2/src/lib.rs:1484.";
        assert_eq!(
            zenoh_words(zenoh),
            "/tmp/bad.json5: JSON error: unknown field `bogus`, expected one of `id`, `mode` (line 1, column 102)"
        );
        assert_eq!(zenoh_words("E: Message { msg: \"say \\\"hi\\\"\", location: None }"), "E: say \"hi\"");
        let unparsed = "Message { msg: \"no end";
        assert_eq!(zenoh_words(unparsed), unparsed);
        assert_eq!(zenoh_words("E: Message { msg: \"two\\nlines\", location: None }"), "E: two\nlines");
        let unicode = "E: Message { msg: \"\\u{1b}\", location: None }";
        assert_eq!(zenoh_words(unicode), unicode, "left as it is");
    }
}
