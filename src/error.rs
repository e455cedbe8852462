//! Library errors. Each names the field or key, the value, and what is allowed, in one line.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum Error {
    /// A scene parameter is out of range.
    #[error("invalid {field} = {value}: {allowed}")]
    Param {
        field: &'static str,
        value: String,
        allowed: String,
    },
    /// More dipoles were asked for than fit.
    #[error("N_d = {asked} dipoles do not fit: {reason}")]
    TooManyDipoles { asked: usize, reason: String },
    /// A network file is malformed.
    #[error("network file: {0}")]
    NetworkJson(String),
    /// Reading or writing a file.
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn param(field: &'static str, value: impl ToString, allowed: impl ToString) -> Error {
        Error::Param {
            field,
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
}
