//! Value parsers for numeric command-line arguments: every number a user types is checked
//! against the range the command can use, so a bad one is a clap error (exit 2) naming the
//! option, never a panic or a run that cannot end.

/// A number of seconds to wait: finite, positive, at most a day.
pub fn seconds(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 && v <= 86_400.0 {
        Ok(v)
    } else {
        Err(format!(
            "{s} s is out of range (more than 0, at most 86400)"
        ))
    }
}

/// A time offset in seconds: finite, not negative.
pub fn offset_seconds(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} s is negative"))
    }
}

/// A positive finite factor (scales, rates), at most 10^6.
pub fn factor(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 && v <= 1e6 {
        Ok(v)
    } else {
        Err(format!("{s} is out of range (more than 0, at most 1e6)"))
    }
}

/// [`factor`], as an `f32`.
pub fn factor_f32(s: &str) -> Result<f32, String> {
    factor(s).map(|v| v as f32)
}

/// A finite number, not negative, at most 10^6 (weights).
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if (0.0..=1e6).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s} is out of range (0 to 1e6)"))
    }
}

/// A table height in the robot base frame, metres: −1 to 1.
pub fn table_z(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if (-1.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s} is out of range (-1 to 1 m)"))
    }
}

/// An image side in pixels: 8 to 8192.
pub fn image_side(s: &str) -> Result<u32, String> {
    in_range(s, 8, 8192)
}

/// [`image_side`], as a `usize`.
pub fn image_side_usize(s: &str) -> Result<usize, String> {
    image_side(s).map(|v| v as usize)
}

/// A count of things to make or process: 1 to 10^7.
pub fn count(s: &str) -> Result<usize, String> {
    in_range(s, 1, 10_000_000).map(|v| v as usize)
}

/// [`count`], as a `u64`.
pub fn count_u64(s: &str) -> Result<u64, String> {
    in_range(s, 1, 10_000_000).map(u64::from)
}

fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|e| format!("`{s}`: {e}"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a finite number"))
    }
}

fn in_range(s: &str, lo: u32, hi: u32) -> Result<u32, String> {
    let v: u64 = s.trim().parse().map_err(|e| format!("`{s}`: {e}"))?;
    if (u64::from(lo)..=u64::from(hi)).contains(&v) {
        Ok(v as u32)
    } else {
        Err(format!("{v} is out of range ({lo} to {hi})"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use psi_testkit::proptest::prelude::*;

    #[test]
    fn any_text_is_a_number_in_range_or_refused() {
        let numbers = prop_oneof![
            "\\PC{0,24}",
            any::<f64>().prop_map(|v| v.to_string()),
            any::<i64>().prop_map(|v| v.to_string()),
            any::<u128>().prop_map(|v| v.to_string()),
        ];
        psi_testkit::check("numeric arguments", numbers, |s| {
            let ok = |r: Result<f64, String>, lo: f64, hi: f64| match r {
                Ok(v) if !(v.is_finite() && v >= lo && v <= hi) => Err(format!("{s} gave {v}")),
                _ => Ok(()),
            };
            ok(seconds(&s), 0.0, 86_400.0)?;
            ok(offset_seconds(&s), 0.0, f64::MAX)?;
            ok(factor(&s), 0.0, 1e6)?;
            ok(non_negative(&s), 0.0, 1e6)?;
            ok(image_side(&s).map(f64::from), 8.0, 8192.0)?;
            ok(count(&s).map(|v| v as f64), 1.0, 1e7)?;
            Ok(())
        });
    }

    #[test]
    fn numbers_out_of_range_are_refused_with_a_reason() {
        for bad in ["inf", "-inf", "nan", "1e300", "0", "-1", "", "x"] {
            assert!(seconds(bad).is_err(), "{bad}");
        }
        assert_eq!(seconds("2.5"), Ok(2.5));
        assert!(image_side("0").is_err() && image_side("99999").is_err());
        assert_eq!(image_side("640"), Ok(640));
        assert!(count("0").is_err() && count("18446744073709551616").is_err());
        assert!(offset_seconds("-0.5").is_err() && offset_seconds("nan").is_err());
        assert!(factor("0").is_err() && factor("inf").is_err());
    }
}
