//! The outcome of one fit: `ok` or why not, as a closed set of codes.

use crate::preprocess::{InvalidKind, PreprocessError};
use std::fmt;

/// What became of one model's fit of one curve. [`Status::code`] is the
/// short code the tables and the wire carry (`status` column).
///
/// ```
/// use afmfit::fit::Status;
/// assert_eq!(Status::NoContact.code(), "no_contact");
/// assert_eq!(Status::from_code("no_contact"), Some(Status::NoContact));
/// assert!(Status::Ok.is_ok() && !Status::Shed.is_ok());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Status {
    /// The fit succeeded.
    Ok,
    /// A calibration or setting the curve needs is missing (spring
    /// constant, sensitivity).
    MissingMetadata,
    /// The curve or its approach segment has no points.
    Empty,
    /// Too few finite points to fit.
    TooFewPoints,
    /// The curve has no approach segment.
    NoApproach,
    /// No force (or deflection) signal.
    NoForce,
    /// No height signal.
    NoHeight,
    /// Columns of different lengths.
    LengthMismatch,
    /// The approach tip position does not decrease toward the sample.
    NonMonotonic,
    /// Metadata out of any physical range (spring constant, tip radius…).
    AbsurdMetadata,
    /// The force never rises above the baseline: no contact to fit.
    NoContact,
    /// KVM needs the approach velocity and the curve gives none.
    MissingVelocity,
    /// The solver failed.
    FitFailed,
    /// The curve or its file could not be read (batch and view only).
    ReadError,
    /// The streaming fitter dropped the curve unfitted under overload.
    Shed,
    /// The streaming fitter answered a curve without fitting it (its job
    /// ended without a result).
    Skipped,
}

impl Status {
    /// Every status, `Ok` first.
    pub const ALL: [Status; 16] = [
        Status::Ok,
        Status::MissingMetadata,
        Status::Empty,
        Status::TooFewPoints,
        Status::NoApproach,
        Status::NoForce,
        Status::NoHeight,
        Status::LengthMismatch,
        Status::NonMonotonic,
        Status::AbsurdMetadata,
        Status::NoContact,
        Status::MissingVelocity,
        Status::FitFailed,
        Status::ReadError,
        Status::Shed,
        Status::Skipped,
    ];

    /// The short code of the `status` column and field.
    pub fn code(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::MissingMetadata => "missing_metadata",
            Status::Empty => "empty",
            Status::TooFewPoints => "too_few_points",
            Status::NoApproach => "no_approach",
            Status::NoForce => "no_force",
            Status::NoHeight => "no_height",
            Status::LengthMismatch => "length_mismatch",
            Status::NonMonotonic => "non_monotonic",
            Status::AbsurdMetadata => "absurd_metadata",
            Status::NoContact => "no_contact",
            Status::MissingVelocity => "missing_velocity",
            Status::FitFailed => "fit_failed",
            Status::ReadError => "read_error",
            Status::Shed => "shed",
            Status::Skipped => "skipped",
        }
    }

    /// The status of a code read from a table or a message (`None` for a
    /// code this version does not know).
    pub fn from_code(code: &str) -> Option<Status> {
        Status::ALL.into_iter().find(|s| s.code() == code)
    }

    /// True for [`Status::Ok`].
    pub fn is_ok(self) -> bool {
        self == Status::Ok
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.code())
    }
}

impl From<&PreprocessError> for Status {
    fn from(e: &PreprocessError) -> Status {
        match e {
            PreprocessError::MissingMetadata { .. } => Status::MissingMetadata,
            PreprocessError::Invalid { kind, .. } => match kind {
                InvalidKind::Empty => Status::Empty,
                InvalidKind::TooFewPoints => Status::TooFewPoints,
                InvalidKind::NoApproach => Status::NoApproach,
                InvalidKind::NoForce => Status::NoForce,
                InvalidKind::NoHeight => Status::NoHeight,
                InvalidKind::LengthMismatch => Status::LengthMismatch,
                InvalidKind::NonMonotonic => Status::NonMonotonic,
                InvalidKind::AbsurdMetadata => Status::AbsurdMetadata,
            },
        }
    }
}
