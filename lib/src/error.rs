//! Errors that say which file failed and why, in the user's terms.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system refused to read or write a file.
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A file was read but its contents are wrong (truncated, bad header, bad dtype, bad labels, …).
    #[error("{}: {message}", path.display())]
    Format { path: PathBuf, message: String },
    /// An argument or an in-memory value is invalid (no file involved).
    #[error("{0}")]
    Invalid(String),
    /// A setting has a value it cannot take. `setting` is its name in the domain's words ("learning
    /// rate"); a tool names its own flag for it with [`Error::naming_flags`].
    #[error("{setting}: {message}")]
    Setting { setting: &'static str, message: String },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }
    pub fn format(path: impl AsRef<Path>, message: impl Into<String>) -> Self {
        Error::Format { path: path.as_ref().to_path_buf(), message: message.into() }
    }
    pub fn invalid(message: impl Into<String>) -> Self {
        Error::Invalid(message.into())
    }
    pub fn setting(setting: &'static str, message: impl Into<String>) -> Self {
        Error::Setting { setting, message: message.into() }
    }

    /// The error as a tool reports it: a [`Error::Setting`] named by the tool's flag for it, from
    /// `flags` of (setting, flag) pairs; every other error as it is.
    pub fn naming_flags(self, flags: &[(&str, &str)]) -> Self {
        match self {
            Error::Setting { setting, message } => match flags.iter().find(|(s, _)| *s == setting) {
                Some((_, flag)) => Error::Invalid(format!("{flag} ({setting}): {message}")),
                None => Error::Setting { setting, message },
            },
            other => other,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Error;

    #[test]
    fn a_tool_names_its_flag_for_a_setting() {
        let e = Error::setting("learning rate", "must be a positive number, got -1");
        assert_eq!(e.to_string(), "learning rate: must be a positive number, got -1");
        let named = e.naming_flags(&[("batch size", "--batch-size"), ("learning rate", "--learning-rate")]);
        assert_eq!(named.to_string(), "--learning-rate (learning rate): must be a positive number, got -1");
        let other = Error::setting("seed", "x").naming_flags(&[("learning rate", "--learning-rate")]);
        assert_eq!(other.to_string(), "seed: x");
    }
}
