//! How the chunks of a log file are compressed: none, lz4 or zstd.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Compression of the chunks of a log file ([`super::LogOptions::compression`];
/// `log_compression` in the daemon's TOML, `--log-compression` on
/// `afmfit serve`). Every MCAP reader (the crate's own, Python `mcap`,
/// Foxglove) reads all three; the choice trades file size against the
/// writer thread's CPU time.
///
/// ```
/// use afmfit::mcap_log::LogCompression;
/// assert_eq!("lz4".parse::<LogCompression>().unwrap(), LogCompression::Lz4);
/// assert_eq!(LogCompression::default().name(), "zstd");
/// assert!("gzip".parse::<LogCompression>().unwrap_err().to_string().contains("none, lz4 or zstd"));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogCompression {
    /// Chunks stored as written: no compression work at all, the largest
    /// files.
    None,
    /// LZ4 frames at lz4's default (fast) level: little CPU time; on raw
    /// float samples, little saved either.
    Lz4,
    /// zstd at [`super::LogOptions::compression_level`] (default −3, one of
    /// zstd's fast levels). The default.
    #[default]
    Zstd,
}

impl LogCompression {
    /// Every choice, in the order the documentation gives them.
    pub const ALL: [LogCompression; 3] = [
        LogCompression::None,
        LogCompression::Lz4,
        LogCompression::Zstd,
    ];

    /// The names as written in TOML and on the command line.
    pub const NAMES: [&'static str; 3] = ["none", "lz4", "zstd"];

    /// The name: `none`, `lz4` or `zstd`.
    pub fn name(self) -> &'static str {
        match self {
            LogCompression::None => "none",
            LogCompression::Lz4 => "lz4",
            LogCompression::Zstd => "zstd",
        }
    }

    /// The MCAP writer's setting.
    pub(crate) fn mcap(self) -> Option<mcap::Compression> {
        match self {
            LogCompression::None => None,
            LogCompression::Lz4 => Some(mcap::Compression::Lz4),
            LogCompression::Zstd => Some(mcap::Compression::Zstd),
        }
    }
}

impl fmt::Display for LogCompression {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is not a [`LogCompression`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a log compression: use none, lz4 or zstd")]
pub struct UnknownCompression(pub String);

impl FromStr for LogCompression {
    type Err = UnknownCompression;

    /// `none`, `lz4` or `zstd` (exactly; surrounding spaces are ignored).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LogCompression::ALL
            .into_iter()
            .find(|c| c.name() == s.trim())
            .ok_or_else(|| UnknownCompression(s.to_owned()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for (c, n) in LogCompression::ALL.into_iter().zip(LogCompression::NAMES) {
            assert_eq!(c.name(), n);
            assert_eq!(n.parse::<LogCompression>().ok(), Some(c));
            assert_eq!(
                serde_json::to_string(&c).ok(),
                Some(format!("{n:?}")),
                "serialised as its name"
            );
        }
        assert!("ZSTD".parse::<LogCompression>().is_err());
    }
}
