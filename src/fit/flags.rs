//! Warnings attached to a fit that succeeded: a closed set of flags, kept
//! in the order they were raised.

use std::fmt;

/// One warning about a fit.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Flag {
    /// An elastic model's E sits on its bound (E ≥ 0).
    EAtBound,
    /// KVM's E0 sits on its bound.
    E0AtBound,
    /// KVM's E1 sits on its bound.
    E1AtBound,
    /// KVM's η sits on its bound.
    EtaAtBound,
    /// KVM's λ is within 0.5 % of its lower bound.
    LambdaAtLowerBound,
    /// KVM's λ is within 0.5 % of its upper bound.
    LambdaAtUpperBound,
    /// The solver stopped before converging.
    NotConverged,
    /// The contact point is at an end of the searched range.
    ContactPointAtRangeEdge,
    /// Fewer than 10 points in contact.
    FewPointsInContact,
    /// η from the force jump was asked for but could not be had; the text
    /// says why (η was fitted instead).
    EtaJumpUnavailable(String),
    /// No tip radius was given nor found in the file: the default 2.5 µm
    /// was used.
    TipRadiusDefault,
    /// The contact is marginal: the contact model explains the approach
    /// better than a tilted baseline, but not clearly, or its contact
    /// force is only a few noise widths (the text gives both numbers; see
    /// [`contact_evidence`](super::contact_evidence)).
    WeakContact(String),
    /// The curve holds more than one approach–retract cycle (a new
    /// approach after a retract); only the first is fitted (the text says
    /// how many there are).
    LaterCyclesNotFitted(String),
}

impl Flag {
    /// The flag's name in the `flags` column (without any detail).
    pub fn name(&self) -> &'static str {
        match self {
            Flag::EAtBound => "E_at_bound",
            Flag::E0AtBound => "E0_at_bound",
            Flag::E1AtBound => "E1_at_bound",
            Flag::EtaAtBound => "eta_at_bound",
            Flag::LambdaAtLowerBound => "lambda_at_lower_bound",
            Flag::LambdaAtUpperBound => "lambda_at_upper_bound",
            Flag::NotConverged => "not_converged",
            Flag::ContactPointAtRangeEdge => "contact_point_at_range_edge",
            Flag::FewPointsInContact => "few_points_in_contact",
            Flag::EtaJumpUnavailable(_) => "eta_jump_unavailable",
            Flag::TipRadiusDefault => "tip_radius_default",
            Flag::WeakContact(_) => "weak_contact",
            Flag::LaterCyclesNotFitted(_) => "later_cycles_not_fitted",
        }
    }

    /// One flag of each kind (details empty), in declaration order: what
    /// the tables and the schema must document.
    pub fn every_kind() -> [Flag; 13] {
        [
            Flag::EAtBound,
            Flag::E0AtBound,
            Flag::E1AtBound,
            Flag::EtaAtBound,
            Flag::LambdaAtLowerBound,
            Flag::LambdaAtUpperBound,
            Flag::NotConverged,
            Flag::ContactPointAtRangeEdge,
            Flag::FewPointsInContact,
            Flag::EtaJumpUnavailable(String::new()),
            Flag::TipRadiusDefault,
            Flag::WeakContact(String::new()),
            Flag::LaterCyclesNotFitted(String::new()),
        ]
    }

    fn same_kind(&self, other: &Flag) -> bool {
        std::mem::discriminant(self) == std::mem::discriminant(other)
    }
}

impl fmt::Display for Flag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Flag::EtaJumpUnavailable(why)
            | Flag::WeakContact(why)
            | Flag::LaterCyclesNotFitted(why) => {
                write!(f, "{} ({why})", self.name())
            }
            _ => f.write_str(self.name()),
        }
    }
}

/// The flags of one fit: each kind at most once, in the order raised.
/// Displayed `;`-separated, as the `flags` column carries them.
///
/// ```
/// use afmfit::fit::{Flag, Flags};
/// let mut f = Flags::default();
/// f.insert(Flag::NotConverged);
/// f.insert(Flag::EtaJumpUnavailable("no retract segment".into()));
/// f.insert(Flag::NotConverged);
/// assert!(f.contains(&Flag::NotConverged));
/// assert_eq!(f.to_string(), "not_converged;eta_jump_unavailable (no retract segment)");
/// ```
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Flags(Vec<Flag>);

impl Flags {
    /// Adds `flag` unless a flag of its kind is already there.
    pub fn insert(&mut self, flag: Flag) {
        if !self.contains(&flag) {
            self.0.push(flag);
        }
    }

    /// True when a flag of `flag`'s kind is set (details are not compared).
    pub fn contains(&self, flag: &Flag) -> bool {
        self.0.iter().any(|f| f.same_kind(flag))
    }

    /// True when no flag is set.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The flags in the order raised.
    pub fn iter(&self) -> impl Iterator<Item = &Flag> {
        self.0.iter()
    }
}

impl fmt::Display for Flags {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, flag) in self.0.iter().enumerate() {
            if i > 0 {
                f.write_str(";")?;
            }
            write!(f, "{flag}")?;
        }
        Ok(())
    }
}
