//! Byte counts as people write them (`512M`, `1.5G`, `2T`): the command
//! line's `--max-memory` and Python's `max_memory='64M'` read them here.

/// Why a byte count was refused ([`parse_bytes`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BytesError {
    /// Not a number with an optional suffix.
    #[error("expected bytes like 512M or 1.5G (suffixes K, M, G, T: powers of 1024), got {0:?}")]
    Syntax(String),
    /// A fraction of a byte (`1.5` without a suffix, `0.3K`).
    #[error("{0:?} is not a whole number of bytes")]
    Fraction(String),
    /// More than `u64::MAX` bytes.
    #[error("{0:?} is more bytes than 2^64")]
    TooLarge(String),
}

/// A byte count: digits with an optional decimal fraction, then an optional
/// suffix K, M, G or T (either case; powers of 1024; `B` or, after a
/// suffix, `iB` may follow: `64MiB`, `2GB`, `100B`), surrounding space
/// ignored. The value must be a whole number of bytes (`1.5K` is 1536,
/// `0.3K` is refused) and fit a `u64`; computed exactly, in integers.
pub fn parse_bytes(s: &str) -> Result<u64, BytesError> {
    let t = s.trim();
    let syntax = || BytesError::Syntax(s.to_string());
    let unit = match t.strip_suffix("iB") {
        Some(u) if u.ends_with(|c: char| c.is_ascii_alphabetic()) => u,
        _ => t.strip_suffix('B').unwrap_or(t),
    };
    let (num, shift) = match unit.char_indices().last() {
        Some((i, c)) if c.is_ascii_alphabetic() => {
            let shift = match c.to_ascii_uppercase() {
                'K' => 10,
                'M' => 20,
                'G' => 30,
                'T' => 40,
                _ => return Err(syntax()),
            };
            (&unit[..i], shift)
        }
        _ => (unit, 0),
    };
    let (int, frac) = num.split_once('.').unwrap_or((num, ""));
    let digits = |d: &str| d.bytes().all(|b| b.is_ascii_digit());
    if (int.is_empty() && frac.is_empty()) || num.ends_with('.') || !digits(int) || !digits(frac) {
        return Err(syntax());
    }
    let big = || BytesError::TooLarge(s.to_string());
    let int: u128 = match int {
        "" => 0,
        d => d.parse().map_err(|_| big())?,
    };
    // frac / 10^n * 2^shift is whole only when 5^n divides frac and, frac
    // then odd (its trailing zeros gone), n <= shift: at most 40 digits
    // (38 taken here, which u128 holds)
    let frac = frac.trim_end_matches('0');
    let n = frac.len() as u32;
    let part = if n == 0 {
        0
    } else {
        let f: u128 = frac
            .parse()
            .ok()
            .filter(|_| n <= shift.min(38))
            .ok_or_else(|| BytesError::Fraction(s.to_string()))?;
        let p5 = 5u128.pow(n);
        if !f.is_multiple_of(p5) {
            return Err(BytesError::Fraction(s.to_string()));
        }
        ((f / p5) << shift) >> n
    };
    let whole = int
        .checked_mul(1 << shift)
        .and_then(|x| x.checked_add(part))
        .ok_or_else(big)?;
    u64::try_from(whole).map_err(|_| big())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn suffixes_and_decimals() {
        for (s, want) in [
            ("0", 0u64),
            ("4096", 4096),
            (" 512M ", 512 << 20),
            ("512m", 512 << 20),
            ("64K", 64 << 10),
            ("3G", 3 << 30),
            ("2T", 2 << 40),
            ("2t", 2 << 40),
            ("1.5G", 3 << 29),
            ("0.5K", 512),
            (".25M", 1 << 18),
            ("1.000K", 1024),
            ("64MiB", 64 << 20),
            ("2GB", 2 << 30),
            ("16777215.999999940395355224609375T", u64::MAX - 0xffff),
            ("100B", 100),
            ("18446744073709551615", u64::MAX),
        ] {
            assert_eq!(parse_bytes(s), Ok(want), "{s:?}");
        }
    }

    #[test]
    fn refusals() {
        for s in [
            "", "M", "1.", ".", "-1G", "1.5.2G", "12X", "1 G", "1e9", "GB", "1KK", "1iB", "1.5X",
        ] {
            assert!(
                matches!(parse_bytes(s), Err(BytesError::Syntax(_))),
                "{s:?}: {:?}",
                parse_bytes(s)
            );
        }
        for s in ["1.5", "0.3K", "1.0000000001G"] {
            assert!(
                matches!(parse_bytes(s), Err(BytesError::Fraction(_))),
                "{s:?}: {:?}",
                parse_bytes(s)
            );
        }
        for s in [
            "18446744073709551616",
            "16777216T",
            "99999999999999999999999999999999999999999",
        ] {
            assert!(
                matches!(parse_bytes(s), Err(BytesError::TooLarge(_))),
                "{s:?}: {:?}",
                parse_bytes(s)
            );
        }
        assert!(parse_bytes("12X").unwrap_err().to_string().contains("512M"));
    }
}
