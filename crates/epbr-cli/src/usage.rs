//! Usage errors: bad arguments, found before any input is read or output written. The
//! process exits 2 for them (as clap does for the ones it finds), 1 for everything else.

/// A bad argument, with what is wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// Return a usage error from the enclosing function.
macro_rules! usage_bail {
    ($($arg:tt)*) => {
        return Err(anyhow::Error::new($crate::usage::UsageError(format!($($arg)*))))
    };
}
pub(crate) use usage_bail;
