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
    pub(crate) fn param(
        field: &'static str,
        value: impl ToString,
        allowed: impl ToString,
    ) -> Error {
        Error::Param {
            field,
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
}

/// The variant of `E` named `s` (as clap and serde spell it), or the message
/// "`s`: allowed are a, b, c" naming every variant: one parser for the method, precision and
/// backend names of scene files, flags and records.
pub(crate) fn choice<E: clap::ValueEnum>(s: &str) -> std::result::Result<E, String> {
    E::from_str(s, false).map_err(|_| {
        let names: Vec<String> = E::value_variants()
            .iter()
            .filter_map(|v| v.to_possible_value())
            .map(|v| v.get_name().to_string())
            .collect();
        format!("{s:?}: allowed are {}", names.join(", "))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_choice_is_parsed_by_its_name_or_every_name_is_listed() {
        assert_eq!(
            choice::<crate::solve::Method>("newton"),
            Ok(crate::solve::Method::Newton)
        );
        assert_eq!(
            choice::<crate::run::Precision>("f32"),
            Ok(crate::run::Precision::F32)
        );
        assert_eq!(
            choice::<crate::solve::Method>("Newton").unwrap_err(),
            "\"Newton\": allowed are fire, cg, newton"
        );
        assert_eq!(
            choice::<crate::gpu::Backend>("tpu").unwrap_err(),
            "\"tpu\": allowed are auto, gpu, cpu"
        );
    }
}
