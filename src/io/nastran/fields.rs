//! Nastran field text: splitting physical lines into fields (small, large, free), parsing
//! integers and reals (`1.-3`, `1.+8`, `1.D3`, `.5`), and formatting reals to a field width.

/// Field format of one physical line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum LineStyle {
    /// 8-character fields, 8 data fields a line.
    #[default]
    Small,
    /// 16-character fields (`GRID*`, `*` continuation), 4 data fields a line.
    Large,
    /// Comma-separated.
    Free,
}

/// The data fields of one card, trimmed, stored in one reusable buffer (no per-line allocation).
#[derive(Clone, Debug, Default)]
pub struct Fields {
    buf: Vec<u8>,
    ranges: Vec<(u32, u32)>,
}

impl Fields {
    /// Forget all fields (keeps the capacity).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.ranges.clear();
    }
    /// Append a field (trimmed).
    pub fn push(&mut self, s: &[u8]) {
        let s = trim(s);
        let a = self.buf.len() as u32;
        self.buf.extend_from_slice(s);
        self.ranges.push((a, self.buf.len() as u32));
    }
    /// Append blank fields until there are `n`.
    pub fn pad_to(&mut self, n: usize) {
        while self.ranges.len() < n {
            let a = self.buf.len() as u32;
            self.ranges.push((a, a));
        }
    }
    /// Number of fields.
    pub fn len(&self) -> usize {
        self.ranges.len()
    }
    /// True without fields.
    pub fn is_empty(&self) -> bool {
        self.ranges.is_empty()
    }
    /// Field `i` (0 = first data field after the card name); empty past the end.
    #[inline]
    pub fn get(&self, i: usize) -> &[u8] {
        match self.ranges.get(i) {
            Some(&(a, b)) => &self.buf[a as usize..b as usize],
            None => &[],
        }
    }
}

/// Trim ASCII whitespace on both sides.
#[inline]
pub fn trim(s: &[u8]) -> &[u8] {
    let mut a = 0;
    let mut b = s.len();
    while a < b && s[a].is_ascii_whitespace() {
        a += 1;
    }
    while b > a && s[b - 1].is_ascii_whitespace() {
        b -= 1;
    }
    &s[a..b]
}

/// The text before a `$` comment.
#[inline]
pub fn strip_comment(s: &[u8]) -> &[u8] {
    match memchr::memchr(b'$', s) {
        Some(i) => &s[..i],
        None => s,
    }
}

/// True when the text is only whitespace.
#[inline]
pub fn is_blank(s: &[u8]) -> bool {
    s.iter().all(|b| b.is_ascii_whitespace())
}

/// Case-insensitive ASCII prefix test.
#[inline]
pub fn starts_with_ci(s: &[u8], prefix: &[u8]) -> bool {
    s.len() >= prefix.len() && s[..prefix.len()].eq_ignore_ascii_case(prefix)
}

/// Expand tabs to 8-column stops into `out`.
pub fn expand_tabs(s: &[u8], out: &mut Vec<u8>) {
    out.clear();
    for &c in s {
        if c == b'\t' {
            let n = 8 - out.len() % 8;
            out.extend(std::iter::repeat_n(b' ', n));
        } else {
            out.push(c);
        }
    }
}

/// What [`split_line`] found on a line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LineHead {
    /// The name field (field 1), trimmed, as a range of the comment-stripped line.
    pub name: (usize, usize),
    /// Field format of the line.
    pub style: LineStyle,
    /// Data fields a full line of this kind holds (8, or 4 for large field).
    pub per_line: usize,
}

/// Split one comment-stripped, non-blank physical line: returns the name field and appends the
/// data fields (fields 2-9; field 10, the continuation marker, and columns past 72 are ignored
/// for fixed field) to `fields`. `tab` is scratch for tab expansion.
pub fn split_line(data: &[u8], tab: &mut Vec<u8>, fields: &mut Fields) -> LineHead {
    if let Some(c) = memchr::memchr(b',', data) {
        // Free field.
        let name = trim_range(data, 0, c);
        let nm = &data[name.0..name.1];
        let large = nm.ends_with(b"*") || nm.starts_with(b"*");
        let per_line = if large { 4 } else { 8 };
        let mut k = 0usize;
        for f in data[c + 1..].split(|&b| b == b',') {
            if k == per_line {
                // Field 10: a continuation marker when blank or `+`/`*`-marked; anything else
                // is data that wrapped.
                let t = trim(f);
                k += 1;
                if t.is_empty() || t[0] == b'+' || t[0] == b'*' {
                    continue;
                }
            }
            fields.push(f);
            k += 1;
        }
        return LineHead {
            name,
            style: LineStyle::Free,
            per_line,
        };
    }
    // Name: up to column 8 or the first tab.
    let name_end = data
        .iter()
        .take(8)
        .position(|&b| b == b'\t')
        .unwrap_or(data.len().min(8));
    let name = trim_range(data, 0, name_end);
    let nm = &data[name.0..name.1];
    let large = nm.ends_with(b"*") || nm.starts_with(b"*");
    let line: &[u8] = if memchr::memchr(b'\t', data).is_some() {
        expand_tabs(data, tab);
        tab
    } else {
        data
    };
    let (w, n) = if large { (16, 4) } else { (8, 8) };
    for i in 0..n {
        let a = 8 + i * w;
        let b = a + w;
        fields.push(if a >= line.len() {
            &[]
        } else {
            &line[a..b.min(line.len())]
        });
    }
    LineHead {
        name,
        style: if large {
            LineStyle::Large
        } else {
            LineStyle::Small
        },
        per_line: n,
    }
}

fn trim_range(s: &[u8], mut a: usize, mut b: usize) -> (usize, usize) {
    while a < b && s[a].is_ascii_whitespace() {
        a += 1;
    }
    while b > a && s[b - 1].is_ascii_whitespace() {
        b -= 1;
    }
    (a, b)
}

/// Parse an integer field (optional sign, up to 18 digits). `None` when blank or not an integer.
#[inline]
pub fn parse_int(s: &[u8]) -> Option<i64> {
    let s = trim(s);
    let (neg, d) = match s.first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    if d.is_empty() || d.len() > 18 {
        return None;
    }
    let mut v: i64 = 0;
    for &c in d {
        if !c.is_ascii_digit() {
            return None;
        }
        v = v * 10 + (c - b'0') as i64;
    }
    Some(if neg { -v } else { v })
}

/// Parse a real field: `1.5`, `-2.`, `.5`, `7` (integers are accepted), `1.E3`, `1.D3`,
/// `1.5-3` / `1.+8` (exponent without `E`). `None` when blank or malformed. The result may be
/// infinite for huge exponents; callers check.
#[inline]
pub fn parse_real(s: &[u8]) -> Option<f64> {
    let s = trim(s);
    if s.is_empty() || s.len() > 48 {
        return None;
    }
    let mut b = [0u8; 56];
    let mut n = 0usize;
    let mut digit = false;
    let mut exp = false;
    for (i, &c) in s.iter().enumerate() {
        match c {
            b'0'..=b'9' => {
                digit = true;
                b[n] = c;
                n += 1;
            }
            b'.' => {
                if exp {
                    return None;
                }
                b[n] = c;
                n += 1;
            }
            b'e' | b'E' | b'd' | b'D' => {
                if exp || !digit {
                    return None;
                }
                exp = true;
                b[n] = b'e';
                n += 1;
            }
            b'+' | b'-' => {
                if i == 0 || b[n - 1] == b'e' {
                    b[n] = c;
                    n += 1;
                } else {
                    if exp || !digit {
                        return None;
                    }
                    exp = true;
                    b[n] = b'e';
                    b[n + 1] = c;
                    n += 2;
                }
            }
            _ => return None,
        }
    }
    std::str::from_utf8(&b[..n]).ok()?.parse::<f64>().ok()
}

/// Whether [`format_real`]`(v, width)` reads back as exactly `v`. The quick refusal: a text
/// that reads back as `v` has at least the significant digits of `v`'s shortest round-trip
/// text, and `format_real` also writes a decimal point (and a sign for a negative value), so
/// more digits than `width - 1` (`width - 2` when negative) cannot fit; else the text is made
/// and read back.
pub fn fits_exactly(v: f64, width: usize) -> bool {
    if v != 0.0 && v.is_finite() {
        use std::io::Write;
        let mut buf = [0u8; 40];
        let mut cur = std::io::Cursor::new(&mut buf[..]);
        if write!(cur, "{:e}", v.abs()).is_ok() {
            let n = cur.position() as usize;
            let digits = buf[..n]
                .iter()
                .take_while(|&&b| b != b'e')
                .filter(|b| b.is_ascii_digit())
                .count();
            if digits + 1 + usize::from(v < 0.0) > width {
                return false;
            }
        }
    }
    parse_real(format_real(v, width).as_bytes()) == Some(v)
}

/// The most precise text of `v` that fits in `width` characters (8 or 16): fixed point
/// (`.123456`, `-1234.56`) or exponent without `E` (`-1.2345+3`), whichever loses less.
pub fn format_real(v: f64, width: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return "0.".to_string();
    }
    // Fast path: the shortest round-trip text (exact) when it fits the field.
    let exact = tidy_fixed(format!("{v}"));
    if exact.len() <= width {
        return exact;
    }
    // Second fast path, a value of integer digits that fit (a coordinate of a large deck's new
    // node, -1244.3540548884): the fixed text's last digit is a finer power of ten than the
    // exponent text's (which spends its sign and digits on the exponent), so the decimal
    // grid of the exponent text lies within the fixed one, the nearest fixed text is never
    // farther from `v`, and the search would take it (`searched_real`, which a test checks
    // this against).
    let sign = usize::from(v < 0.0);
    if v.abs() >= 1.0 {
        let int_digits = (v.abs().log10().floor() as i64 + 1).max(1) as usize;
        if sign + int_digits < width {
            let s = tidy_fixed(format!("{:.*}", width - sign - int_digits - 1, v));
            if s.len() <= width {
                return s;
            }
        }
    }
    searched_real(v, width)
}

/// [`format_real`] by search: the nearest fixed and exponent texts that fit, each read back,
/// the nearer one taken (fixed on a tie).
fn searched_real(v: f64, width: usize) -> String {
    let sign = usize::from(v < 0.0);
    let mut best: Option<(f64, String)> = None;
    let mut consider = |s: String| {
        if let Some(x) = parse_real(s.as_bytes()) {
            let err = (x - v).abs();
            if best.as_ref().is_none_or(|(e, _)| err < *e) {
                best = Some((err, s));
            }
        }
    };
    // Fixed point.
    let int_digits = if v.abs() < 1.0 {
        0
    } else {
        (v.abs().log10().floor() as i64 + 1).max(1) as usize
    };
    if sign + int_digits < width {
        let mut p = width - sign - int_digits - 1;
        loop {
            let s = tidy_fixed(format!("{:.*}", p, v));
            if s.len() <= width {
                consider(s);
                break;
            }
            if p == 0 {
                break;
            }
            p -= 1;
        }
    }
    // Exponent.
    let e10 = v.abs().log10().floor() as i64;
    let exp_len = 1 + e10.unsigned_abs().max(1).to_string().len();
    if sign + 2 + exp_len <= width {
        let mut p = width - sign - 2 - exp_len;
        loop {
            let s = format!("{:.*e}", p, v);
            if let Some((m, e)) = s.split_once('e') {
                let e: i64 = e.parse().unwrap_or(0);
                let mut m = m.to_string();
                if m.contains('.') {
                    while m.ends_with('0') {
                        m.pop();
                    }
                } else {
                    m.push('.');
                }
                let t = format!("{m}{}{}", if e < 0 { '-' } else { '+' }, e.unsigned_abs());
                if t.len() <= width {
                    consider(t);
                    break;
                }
            }
            if p == 0 {
                break;
            }
            p -= 1;
        }
    }
    best.map(|b| b.1).unwrap_or_else(|| "0.".to_string())
}

fn tidy_fixed(mut s: String) -> String {
    if !s.contains('.') {
        s.push('.');
    } else {
        while s.ends_with('0') {
            s.pop();
        }
    }
    if let Some(r) = s.strip_prefix("0.") {
        s = format!(".{r}");
    } else if let Some(r) = s.strip_prefix("-0.") {
        s = format!("-.{r}");
    }
    if s == "." || s == "-." {
        s = "0.".to_string();
    }
    s
}

/// Shortest round-trip text of `v` (free field).
pub fn format_free(v: f64) -> String {
    if !v.is_finite() {
        return "0.".into();
    }
    format!("{v:?}")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn split(s: &str) -> (String, LineStyle, Vec<String>) {
        let mut f = Fields::default();
        let mut tab = Vec::new();
        let h = split_line(s.as_bytes(), &mut tab, &mut f);
        let name = String::from_utf8_lossy(&s.as_bytes()[h.name.0..h.name.1]).to_string();
        (
            name,
            h.style,
            (0..f.len())
                .map(|i| String::from_utf8_lossy(f.get(i)).to_string())
                .collect(),
        )
    }

    #[test]
    fn exponent_without_e_is_read_as_a_power_of_ten() {
        assert_eq!(parse_real(b"1.-3"), Some(1e-3));
        assert_eq!(parse_real(b"-2.19-15"), Some(-2.19e-15));
        assert_eq!(parse_real(b"1.+8"), Some(1e8));
        assert_eq!(parse_real(b"-.5+2"), Some(-50.0));
    }

    #[test]
    fn e_and_d_exponents_are_read() {
        assert_eq!(parse_real(b"1.E3"), Some(1000.0));
        assert_eq!(parse_real(b"1.D3"), Some(1000.0));
        assert_eq!(parse_real(b"2.5d-2"), Some(0.025));
        assert_eq!(parse_real(b"1e+2"), Some(100.0));
    }

    #[test]
    fn leading_dot_and_integers_are_reals() {
        assert_eq!(parse_real(b".5"), Some(0.5));
        assert_eq!(parse_real(b"-.25"), Some(-0.25));
        assert_eq!(parse_real(b"7"), Some(7.0));
        assert_eq!(parse_real(b" 12. "), Some(12.0));
    }

    #[test]
    fn malformed_reals_are_rejected() {
        for s in [
            "1.2.3", "abc", ".", "-", "1-", "1e", "nan", "inf", "1..2", "1.-3-4", "1 2", "E5",
            "1.5e3.2",
        ] {
            assert_eq!(parse_real(s.as_bytes()), None, "{s}");
        }
    }

    #[test]
    fn huge_exponents_give_infinity_for_the_caller_to_reject() {
        assert!(parse_real(b"1.+999").is_some_and(|v| v.is_infinite()));
    }

    #[test]
    fn integers_accept_a_sign_and_reject_reals() {
        assert_eq!(parse_int(b" 42 "), Some(42));
        assert_eq!(parse_int(b"-7"), Some(-7));
        assert_eq!(parse_int(b"+7"), Some(7));
        assert_eq!(parse_int(b"1."), None);
        assert_eq!(parse_int(b""), None);
        assert_eq!(parse_int(b"9999999999999999999999"), None);
    }

    #[test]
    fn small_field_slices_touching_numbers_by_column() {
        let (n, st, f) =
            split("CBUSH       2465       1    1685    1490.5773503.5773503.5773503        ");
        assert_eq!((n.as_str(), st), ("CBUSH", LineStyle::Small));
        assert_eq!(
            &f[..6],
            ["2465", "1", "1685", "1490", ".5773503", ".5773503"]
        );
        assert_eq!(f[6], ".5773503");
    }

    #[test]
    fn small_field_ignores_field_ten_and_columns_past_72() {
        let (_, _, f) = split("GRID           1       0      1.      2.      3.       0                +CONT   garbage");
        assert_eq!(f.len(), 8);
        assert_eq!(&f[..6], ["1", "0", "1.", "2.", "3.", "0"]);
        assert_eq!(f[7], "");
    }

    #[test]
    fn tabs_expand_to_eight_column_stops() {
        let (n, _, f) = split("GRID\t1\t\t1.0\t2.0\t3.0");
        assert_eq!(n, "GRID");
        assert_eq!(&f[..5], ["1", "", "1.0", "2.0", "3.0"]);
    }

    #[test]
    fn large_field_lines_hold_four_sixteen_column_fields() {
        let (n, st, f) =
            split("GRID*                  7               0 1.2345678901234 -2.000000000001*G7");
        assert_eq!((n.as_str(), st), ("GRID*", LineStyle::Large));
        assert_eq!(f, ["7", "0", "1.2345678901234", "-2.000000000001"]);
    }

    #[test]
    fn free_field_splits_on_commas_and_drops_the_continuation_marker() {
        let (n, st, f) = split("CQUAD4,1,2,3,4,5,6,,,+C1");
        assert_eq!((n.as_str(), st), ("CQUAD4", LineStyle::Free));
        assert_eq!(f, ["1", "2", "3", "4", "5", "6", "", ""]);
        let (n, _, f) = split("PARAM,POST,-1");
        assert_eq!(n, "PARAM");
        assert_eq!(f, ["POST", "-1"]);
    }

    #[test]
    fn small_format_prefers_the_most_precise_text_that_fits() {
        assert_eq!(format_real(0.123456789, 8), ".1234568");
        assert_eq!(format_real(-1234.56789, 8), "-1234.57");
        assert_eq!(format_real(-1234567.8, 8), "-1.235+6");
        assert_eq!(format_real(1.5e-9, 8), "1.5-9");
        assert_eq!(format_real(100.0, 8), "100.");
        assert_eq!(format_real(0.0, 8), "0.");
        assert_eq!(format_real(-6.22e-15, 8), "-6.22-15");
        for v in [
            1.0e300,
            -3.3e-300,
            12345678.9,
            0.000123456789,
            99999999.6,
            -0.9999999999,
        ] {
            let s = format_real(v, 8);
            assert!(s.len() <= 8, "{s}");
            let back = parse_real(s.as_bytes()).unwrap();
            assert!(((back - v) / v).abs() < 1e-3, "{v} -> {s}");
        }
    }

    #[test]
    fn large_format_keeps_about_fifteen_digits() {
        let v = 1234.567890123456;
        let s = format_real(v, 16);
        assert!(s.len() <= 16);
        assert!((parse_real(s.as_bytes()).unwrap() - v).abs() < 1e-11, "{s}");
    }

    #[test]
    fn free_format_round_trips_exactly() {
        for v in [0.1, -1.0 / 3.0, 1e-300, 6.02214076e23] {
            assert_eq!(parse_real(format_free(v).as_bytes()), Some(v));
        }
    }

    #[test]
    fn the_fast_fixed_text_is_the_one_the_search_finds() {
        // values of every magnitude from 1e-3 to 1e18 with random digits, both signs
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut fast = 0;
        for i in 0..200_000u64 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let m = (x >> 11) as f64 / (1u64 << 53) as f64;
            let e = (i % 22) as i32 - 3;
            let v = if i % 2 == 0 { 1.0 } else { -1.0 } * (1.0 + 9.0 * m) * 10f64.powi(e);
            for width in [8, 16] {
                let s = format_real(v, width);
                assert_eq!(s, searched_real(v, width), "{v:e} in {width}");
                fast += usize::from(tidy_fixed(format!("{v}")).len() > width && v.abs() >= 1.0);
            }
        }
        // most of them are past the exact text, with integer digits
        assert!(fast > 200_000, "{fast}");
    }

    #[test]
    fn fits_exactly_agrees_with_reading_the_text_back() {
        // short values that fit, long ones that do not, signs, tiny and huge exponents
        let mut vals = vec![
            0.0, 1.0, -1.0, 0.5, -0.125, 1234.5, -1234.5, 1.5e-10, -2.5e20,
        ];
        vals.extend([1234567.0, -123456.0, 0.1234567, 1.0 / 3.0, 1e-300, f64::MAX]);
        // a deterministic spread of coordinates as a remesh makes them, and rounded ones
        let mut x = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..20_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = (x >> 11) as f64 / (1u64 << 53) as f64 * 4000.0 - 2000.0;
            vals.push(v);
            vals.push((v * 100.0).round() / 100.0);
            vals.push((v * 1e4).round() / 1e4);
        }
        let mut fits = [0usize; 2];
        for &v in &vals {
            for width in [8, 16] {
                let slow = parse_real(format_real(v, width).as_bytes()) == Some(v);
                assert_eq!(fits_exactly(v, width), slow, "{v} in {width} characters");
                fits[usize::from(slow)] += 1;
            }
        }
        // both answers occur often
        assert!(fits[0] > 10_000 && fits[1] > 10_000, "{fits:?}");
    }
}
