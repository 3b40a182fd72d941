//! The library's one error type. Every fallible function returns [`Result`]; messages name the
//! offending path or field so that a failed run can be diagnosed from the message alone.

use std::path::PathBuf;

/// Everything that can go wrong in the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value (or function argument) outside its allowed range.
    #[error("invalid value for `{field}`: {message}")]
    Config { field: String, message: String },

    /// A filesystem operation failed on `path`.
    #[error("I/O error on `{}`: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },

    /// Building, writing or reading a table (polars errors end up here).
    #[error("table/CSV error: {0}")]
    Csv(String),

    /// Drawing or encoding a figure.
    #[error("plot error: {0}")]
    Plot(String),

    #[error("candle error: {0}")]
    Candle(#[from] candle_core::Error),

    /// The output exists and the caller did not ask to replace it.
    #[error("`{}` already exists; pass --force to overwrite", path.display())]
    Exists { path: PathBuf },

    /// An output that would destroy data it does not own (a directory that is no report or
    /// run of the same command, a runs directory), or an input that contradicts earlier work
    /// (a runs directory made with other settings, a run too large for the machine).
    #[error("`{}`: {reason}", path.display())]
    Refused { path: PathBuf, reason: String },

    /// Input that the product wrote but that is no longer what it wrote (a run directory cut
    /// short, a non-finite number): named, never used.
    #[error("{0}")]
    Damaged(String),

    /// A run diverged (its loss, gradients or parameters became non-finite): recorded as such
    /// in its run directory, never averaged in.
    #[error("{0}")]
    Diverged(String),

    /// SIGINT, SIGTERM or SIGHUP arrived; the work stopped at the next epoch and wrote nothing.
    #[error(
        "interrupted (SIGINT, SIGTERM or SIGHUP): stopped at an epoch boundary; unfinished outputs removed"
    )]
    Interrupted,

    #[error("{0}")]
    Other(String),
}

/// The library's result type.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// An [`Error::Refused`] for `path`.
    pub fn refused(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Error::Refused {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// The process exit code of this error: 2 for bad or damaged input or a refused output
    /// (nothing was done), 3 for a diverged run (`train`: the run directory records it; the
    /// other commands: a diverged run was given), 130 for an interrupt (as a shell reports
    /// SIGINT), 1 for everything else.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Config { .. }
            | Error::Exists { .. }
            | Error::Refused { .. }
            | Error::Damaged(_) => 2,
            Error::Diverged(_) => 3,
            Error::Interrupted => 130,
            _ => 1,
        }
    }

    /// An [`Error::Config`] for `field`.
    pub fn config(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Config {
            field: field.into(),
            message: message.into(),
        }
    }
}

impl From<polars_core::prelude::PolarsError> for Error {
    fn from(e: polars_core::prelude::PolarsError) -> Self {
        Error::Csv(e.to_string())
    }
}
