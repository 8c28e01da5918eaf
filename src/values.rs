//! Command-line values that need more than their type's parser: a count of at least one, a
//! positive number of seconds. Shared by the commands' flags (`cli.rs`) and the benchmarks'
//! (`bench.rs`).

/// A length of time for a flag, in seconds, above zero, as a `Duration`.
pub fn seconds_duration(text: &str) -> Result<std::time::Duration, String> {
    std::time::Duration::try_from_secs_f64(positive_seconds(text)?).map_err(|e| e.to_string())
}

/// A length of time for a flag, in seconds, above zero.
pub fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(seconds) if seconds > 0.0 && seconds.is_finite() => Ok(seconds),
        Ok(_) => Err("must be a positive number of seconds".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// A count for a flag that must be at least 1 (clap names the flag when this refuses).
pub fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("must be at least 1".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(e.to_string()),
    }
}
