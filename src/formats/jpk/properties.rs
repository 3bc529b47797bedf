//! A Java `.properties` parser, hand-written for speed (one pass over the
//! bytes, no per-line allocation), and the reading of values as numbers.

/// One key/value pair: byte ranges into [`Props::text`].
#[derive(Debug, Clone, Copy)]
pub(super) struct Entry {
    key: (usize, usize),
    value: (usize, usize),
}

/// A parsed Java `.properties` file: unescaped keys and values in one
/// string, entries sorted by key (last definition wins), looked up by
/// binary search.
#[derive(Debug, Default)]
pub(super) struct Props {
    text: String,
    pub(super) entries: Vec<Entry>,
}

fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\x0c')
}

fn is_eol(b: u8) -> bool {
    b == b'\n' || b == b'\r'
}

/// First index at or after `i` that is not blank.
fn skip_ws(src: &[u8], i: usize) -> usize {
    i + src
        .get(i..)
        .map_or(0, |s| s.iter().take_while(|&&b| is_ws(b)).count())
}

/// Index of the line terminator at or after `i` (or the end of input).
fn line_end(src: &[u8], i: usize) -> usize {
    src.get(i..)
        .and_then(|s| s.iter().position(|&b| is_eol(b)))
        .map_or(src.len(), |p| i + p)
}

/// Index just past the line terminator at `i` (`\n`, `\r` or `\r\n`).
fn skip_eol(src: &[u8], i: usize) -> usize {
    match src.get(i) {
        Some(b'\r') if src.get(i + 1) == Some(&b'\n') => i + 2,
        Some(b'\r' | b'\n') => i + 1,
        _ => i,
    }
}

/// True when a natural line ends in an odd number of backslashes.
fn continues(line: &[u8]) -> bool {
    line.iter().rev().take_while(|&&b| b == b'\\').count() % 2 == 1
}

/// The next logical line (continuations joined, leading blanks removed),
/// skipping blank and comment lines; `None` at the end of input.
fn next_logical_line<'s>(
    src: &'s [u8],
    pos: &mut usize,
    joined: &'s mut Vec<u8>,
) -> Option<&'s [u8]> {
    loop {
        let start = skip_ws(src, *pos);
        let first = *src.get(start)?;
        let end = line_end(src, start);
        *pos = skip_eol(src, end);
        if is_eol(first) || first == b'#' || first == b'!' {
            continue;
        }
        let natural = src.get(start..end).unwrap_or_default();
        if !continues(natural) {
            return Some(natural);
        }
        joined.clear();
        let mut piece = natural;
        loop {
            joined.extend_from_slice(
                piece
                    .get(..piece.len().saturating_sub(1))
                    .unwrap_or_default(),
            );
            let next = skip_ws(src, *pos);
            if next >= src.len() {
                return Some(&**joined);
            }
            let next_end = line_end(src, next);
            *pos = skip_eol(src, next_end);
            piece = src.get(next..next_end).unwrap_or_default();
            if !continues(piece) {
                joined.extend_from_slice(piece);
                return Some(&**joined);
            }
        }
    }
}

fn hex4(digits: Option<&[u8]>) -> Option<u32> {
    let digits = digits?;
    let mut v = 0u32;
    for &d in digits {
        v = v * 16 + char::from(d).to_digit(16)?;
    }
    Some(v)
}

/// Appends `src` to `out`, resolving Java escapes (`\t \n \r \f \uXXXX`,
/// `\x` → `x`); bytes are ISO-8859-1.
fn unescape(src: &[u8], out: &mut String) {
    let mut i = 0;
    while let Some(rest) = src.get(i..).filter(|r| !r.is_empty()) {
        // Plain ASCII runs are copied whole.
        let run = rest
            .iter()
            .take_while(|&&b| b != b'\\' && b.is_ascii())
            .count();
        if run > 0 {
            if let Some(Ok(plain)) = rest.get(..run).map(std::str::from_utf8) {
                out.push_str(plain);
            }
            i += run;
            continue;
        }
        let Some(&c) = rest.first() else {
            break;
        };
        i += 1;
        if c != b'\\' {
            out.push(char::from(c));
            continue;
        }
        let Some(&e) = src.get(i) else {
            break;
        };
        i += 1;
        match e {
            b't' => out.push('\t'),
            b'n' => out.push('\n'),
            b'r' => out.push('\r'),
            b'f' => out.push('\x0c'),
            b'u' => match hex4(src.get(i..i + 4)) {
                Some(hi) => {
                    i += 4;
                    if (0xD800..0xDC00).contains(&hi)
                        && src.get(i) == Some(&b'\\')
                        && src.get(i + 1) == Some(&b'u')
                    {
                        if let Some(lo) =
                            hex4(src.get(i + 2..i + 6)).filter(|lo| (0xDC00..0xE000).contains(lo))
                        {
                            i += 6;
                            let cp = 0x10000 + ((hi - 0xD800) << 10) + (lo - 0xDC00);
                            out.push(char::from_u32(cp).unwrap_or('\u{FFFD}'));
                            continue;
                        }
                    }
                    out.push(char::from_u32(hi).unwrap_or('\u{FFFD}'));
                }
                None => out.push('u'),
            },
            other => out.push(char::from(other)),
        }
    }
}

impl Props {
    /// Parses the bytes of a `.properties` file (ISO-8859-1, Java syntax).
    pub(super) fn parse(src: &[u8]) -> Props {
        let mut props = Props {
            text: String::with_capacity(src.len()),
            entries: Vec::with_capacity(src.len() / 48),
        };
        let mut joined = Vec::new();
        let mut pos = 0;
        while let Some(line) = next_logical_line(src, &mut pos, &mut joined) {
            props.push_line(line);
        }
        props.finish();
        props
    }

    /// Splits a logical line into key and value (Java rules) and stores them.
    fn push_line(&mut self, line: &[u8]) {
        let mut key_len = line.len();
        let mut value_start = line.len();
        let mut has_sep = false;
        let mut backslash = false;
        for (i, &c) in line.iter().enumerate() {
            if !backslash && (c == b'=' || c == b':') {
                key_len = i;
                value_start = i + 1;
                has_sep = true;
                break;
            }
            if !backslash && is_ws(c) {
                key_len = i;
                value_start = i + 1;
                break;
            }
            backslash = c == b'\\' && !backslash;
        }
        while let Some(&c) = line.get(value_start) {
            if is_ws(c) {
                value_start += 1;
            } else if !has_sep && (c == b'=' || c == b':') {
                has_sep = true;
                value_start += 1;
            } else {
                break;
            }
        }
        let k0 = self.text.len();
        unescape(line.get(..key_len).unwrap_or_default(), &mut self.text);
        let k1 = self.text.len();
        unescape(line.get(value_start..).unwrap_or_default(), &mut self.text);
        let v1 = self.text.len();
        self.entries.push(Entry {
            key: (k0, k1),
            value: (k1, v1),
        });
    }

    /// Sorts the entries by key, keeping the last definition of a key.
    fn finish(&mut self) {
        let text = &self.text;
        let slice = |r: (usize, usize)| text.get(r.0..r.1).unwrap_or_default();
        self.entries.sort_by(|a, b| slice(a.key).cmp(slice(b.key)));
        let mut kept: Vec<Entry> = Vec::with_capacity(self.entries.len());
        for e in self.entries.drain(..) {
            match kept.last_mut() {
                Some(last) if slice(last.key) == slice(e.key) => *last = e,
                _ => kept.push(e),
            }
        }
        self.entries = kept;
    }

    fn slice(&self, r: (usize, usize)) -> &str {
        self.text.get(r.0..r.1).unwrap_or_default()
    }

    /// The value of `key`, as written (not NaN-filtered).
    pub(super) fn get(&self, key: &str) -> Option<&str> {
        let i = self
            .entries
            .binary_search_by(|e| self.slice(e.key).cmp(key))
            .ok()?;
        self.entries.get(i).map(|e| self.slice(e.value))
    }

    /// The value of the key made of `parts` concatenated (no allocation).
    pub(super) fn get_parts(&self, parts: &[&str]) -> Option<&str> {
        let i = self
            .entries
            .binary_search_by(|e| cmp_parts(self.slice(e.key).as_bytes(), parts))
            .ok()?;
        self.entries.get(i).map(|e| self.slice(e.value))
    }

    /// All pairs, sorted by key.
    pub(super) fn iter(&self) -> impl Iterator<Item = (&str, &str)> {
        self.entries
            .iter()
            .map(move |e| (self.slice(e.key), self.slice(e.value)))
    }
}

/// Compares `key` with the concatenation of `parts`, part by part.
pub(super) fn cmp_parts(key: &[u8], parts: &[&str]) -> std::cmp::Ordering {
    use std::cmp::Ordering;
    let mut rest = key;
    for part in parts {
        let part = part.as_bytes();
        let n = rest.len().min(part.len());
        let (head, tail) = rest.split_at(n);
        match head.cmp(part.get(..n).unwrap_or_default()) {
            Ordering::Equal if n < part.len() => return Ordering::Less,
            Ordering::Equal => rest = tail,
            other => return other,
        }
    }
    if rest.is_empty() {
        Ordering::Equal
    } else {
        Ordering::Greater
    }
}

/// A value as a number; NaN (and non-numbers) are `None`.
pub(super) fn parse_f64(s: &str) -> Option<f64> {
    s.trim().parse::<f64>().ok().filter(|v| !v.is_nan())
}

/// True when a value parses as a float NaN (such keys count as absent).
pub(super) fn is_nan_value(s: &str) -> bool {
    let t = s.trim();
    t.len() <= 4 && t.parse::<f64>().is_ok_and(f64::is_nan)
}
