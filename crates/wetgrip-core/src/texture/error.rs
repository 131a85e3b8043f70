//! The texture layer's one error type.

use thiserror::Error;

/// Everything that can be wrong with a texture profile or a request on it.
///
/// Text-format errors carry the 1-based line and column of the offending cell.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TextureError {
    /// The input holds no samples at all.
    #[error("the profile is empty: {0}")]
    Empty(String),
    /// Fewer samples than the operation needs.
    #[error("the profile has {got} valid sample(s); at least {need} are needed")]
    TooFewSamples {
        /// Samples present.
        got: usize,
        /// Samples needed.
        need: usize,
    },
    /// More samples than wetgrip accepts.
    #[error("the profile has more than {max} samples ({got} seen); split or downsample it")]
    TooLarge {
        /// Samples seen before reading stopped.
        got: usize,
        /// The limit.
        max: usize,
    },
    /// A cell or line that cannot be read.
    #[error("line {line}, column {column}: {message}")]
    Parse {
        /// 1-based line number.
        line: usize,
        /// 1-based column (cell) number.
        column: usize,
        /// What was wrong and what is allowed.
        message: String,
    },
    /// A structural problem of a document (JSON or a header) without a cell position.
    #[error("{0}")]
    Format(String),
    /// Two samples at the same distance.
    #[error("duplicate distance {x_mm} mm (lines {first_line} and {second_line}); distances must be unique")]
    DuplicateDistance {
        /// The repeated distance, mm.
        x_mm: f64,
        /// Line of the first occurrence (or sample index + 1 for JSON).
        first_line: usize,
        /// Line of the second occurrence.
        second_line: usize,
    },
    /// Too many dropouts for the physics or the metrics to be meaningful.
    #[error("{count} of {total} samples ({percent:.1} %) are dropouts; at most {limit_percent} % are allowed")]
    TooManyDropouts {
        /// Dropout samples.
        count: usize,
        /// All samples.
        total: usize,
        /// count / total in percent.
        percent: f64,
        /// The allowed maximum, percent.
        limit_percent: f64,
    },
    /// An option or parameter out of its allowed range.
    #[error("{field}: {message}")]
    Invalid {
        /// The parameter's name as the caller spelled it.
        field: String,
        /// What was wrong and what is allowed.
        message: String,
    },
}

impl TextureError {
    pub(crate) fn invalid(field: &str, message: impl Into<String>) -> Self {
        TextureError::Invalid {
            field: field.to_string(),
            message: message.into(),
        }
    }
}
