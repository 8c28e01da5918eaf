//! Keys added to the configs after job ids were first published: left out of a config's
//! serialisation at their default, so that no earlier job's id changes, yet settable by the
//! axes and `--set`, which see every key (`with_every_key`).

thread_local! {
    static EVERY_KEY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// For `#[serde(skip_serializing_if = "left_out_at_default")]`: a key added after job ids were
/// first published is left out of a config's serialisation at its default, so that no earlier
/// job's id changes. Inside `with_every_key` it is written like any other.
pub fn left_out_at_default<T: Default + PartialEq>(value: &T) -> bool {
    !EVERY_KEY.get() && *value == T::default()
}

/// `serialise()` with every key written, those `left_out_at_default` too: the keys the axes
/// and `--set` may set.
pub fn with_every_key<T>(serialise: impl FnOnce() -> T) -> T {
    /// Puts the flag back however `serialise` ends, a panic included.
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            EVERY_KEY.set(self.0);
        }
    }
    let _restore = Restore(EVERY_KEY.replace(true));
    serialise()
}

/// Whether a serialisation under way writes every key (inside `with_every_key`).
pub fn writing_every_key() -> bool {
    EVERY_KEY.get()
}

/// A config value outside its bounds: the key (dotted from the file's top, e.g. `learner.beta`,
/// `curriculum[1].steps`) and why, so that a caller names the key's line or flag without
/// reading the message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{key}: {why}")]
pub struct InvalidKey {
    pub key: String,
    pub why: String,
}

/// `invalid!("learner.{key}", "{value} is outside ...", args...)`: an [`InvalidKey`], both
/// parts formatted.
#[macro_export]
macro_rules! invalid {
    ($key:literal, $($why:tt)+) => {
        $crate::keys::InvalidKey {
            key: format!($key),
            why: format!($($why)+),
        }
    };
}
