//! The largest input a process accepts, one number per kind, each with a default that fits a
//! 640×480 RGB-D pipeline with room to spare, and an environment variable to change it (read
//! once per process):
//!
//! | limit | variable | default | where |
//! |---|---|---|---|
//! | a message (a zenoh sample's payload) | `PSI_MAX_MESSAGE_BYTES` | 64 MiB (a 640×480 RGB-D frame is 1.5 MiB) | zenoh subscribers ignore and count larger samples |
//! | an image side | `PSI_MAX_IMAGE_SIDE` | 8192 px | `EpisodeInfo::check`, episode folders |
//! | an MCAP record or chunk | `PSI_MAX_RECORD_BYTES` | 256 MiB | recordings, journals |
//! | a file read whole (datasets, checkpoints) | `PSI_MAX_FILE_BYTES` | 16 GiB | `Dataset::load`, checkpoints |
//!
//! A variable that is not a positive integer is ignored, with a warning, and the default kept.

use std::sync::OnceLock;

fn from_env(name: &str, default: u64) -> u64 {
    match std::env::var(name) {
        Err(_) => default,
        Ok(v) => match v.trim().parse::<u64>() {
            Ok(n) if n > 0 => n,
            _ => {
                eprintln!("warning: {name}={v:?} is not a positive integer; using {default}");
                default
            }
        },
    }
}

macro_rules! limit {
    ($(#[$doc:meta])* $fn:ident, $var:literal, $default:expr) => {
        $(#[$doc])*
        pub fn $fn() -> u64 {
            static V: OnceLock<u64> = OnceLock::new();
            *V.get_or_init(|| from_env($var, $default))
        }
    };
}

limit!(
    /// The largest message payload a subscriber takes (`PSI_MAX_MESSAGE_BYTES`).
    max_message_bytes,
    "PSI_MAX_MESSAGE_BYTES",
    64 << 20
);
limit!(
    /// The largest image side, pixels (`PSI_MAX_IMAGE_SIDE`).
    max_image_side,
    "PSI_MAX_IMAGE_SIDE",
    8192
);
limit!(
    /// The largest MCAP record or chunk (`PSI_MAX_RECORD_BYTES`).
    max_record_bytes,
    "PSI_MAX_RECORD_BYTES",
    256 << 20
);
limit!(
    /// The largest file read whole (`PSI_MAX_FILE_BYTES`).
    max_file_bytes,
    "PSI_MAX_FILE_BYTES",
    16 << 30
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_variable_that_is_no_positive_integer_keeps_the_default() {
        // SAFETY: this test alone touches these made-up variables.
        unsafe {
            std::env::set_var("PSI_TEST_LIMIT_A", "12");
            std::env::set_var("PSI_TEST_LIMIT_B", "-3");
            std::env::set_var("PSI_TEST_LIMIT_C", "1e9");
        }
        assert_eq!(from_env("PSI_TEST_LIMIT_A", 5), 12);
        assert_eq!(from_env("PSI_TEST_LIMIT_B", 5), 5);
        assert_eq!(from_env("PSI_TEST_LIMIT_C", 5), 5);
        assert_eq!(from_env("PSI_TEST_LIMIT_UNSET", 5), 5);
        assert_eq!(max_image_side(), 8192);
    }
}
