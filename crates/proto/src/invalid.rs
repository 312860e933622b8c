//! The one error every role's configuration check gives: a key whose value
//! is out of range, named with the rule it breaks.

/// A value outside its range.
#[derive(Debug, thiserror::Error)]
#[error("config key `{key}` = {value}: {rule}")]
pub struct InvalidKey {
    /// The key.
    pub key: &'static str,
    /// The offending value.
    pub value: String,
    /// What it must be.
    pub rule: &'static str,
}

/// `Ok` if `ok`, else the key, its value and the rule it breaks.
pub fn check(ok: bool, key: &'static str, value: impl ToString, rule: &'static str) -> Result<(), InvalidKey> {
    if ok {
        Ok(())
    } else {
        Err(InvalidKey {
            key,
            value: value.to_string(),
            rule,
        })
    }
}
