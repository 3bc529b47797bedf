//! What every fuzz target does with its input, shared with the stable test
//! suite (`tests/fuzz_regressions.rs` includes this file with `#[path]`), so
//! a committed crash input is replayed through exactly the code the fuzzer
//! ran. No libFuzzer dependency here.
//!
//! Each target decodes or reads the input and sends every curve that comes
//! out through preprocessing, twice: with the default options and with a
//! variant (turning-point split, tilt, a contact-point estimator and a fit
//! range picked from the input), since a panic there counts too. Errors are
//! fine; a panic, an abort or a hang is a finding.
//!
//! Inputs for the zip-based readers may be given "unpacked" (see
//! [`unpack`]): the harness then writes the members into a stored
//! (uncompressed) zip, so the fuzzer mutates the files the reader parses
//! rather than deflate streams and CRCs. An input starting with `PK` is
//! passed as it is.

#![allow(dead_code)]

use afmfit::curve::{Curve, Metadata};
use afmfit::daemon::assemble::{Assembled, Assembler};
use afmfit::formats::{self, FormatError, ReadOptions};
use afmfit::preprocess::{preprocess, ContactPointMethod, FitRange, PreprocessOptions, SplitMode};
use afmfit::wire::{SegmentMsg, WireEncoding};
use std::io::Write;

/// Every target: (name of the `fuzz_targets/<name>.rs` file and of the
/// corpus directory, what it does).
pub const TARGETS: [(&str, Target); 14] = [
    ("segment_json", Target::SegmentJson),
    ("segment_cbor", Target::SegmentCbor),
    ("jpk", Target::Jpk),
    ("afm_workshop", Target::AfmWorkshop),
    ("afm_workshop_zip", Target::AfmWorkshopZip),
    ("chiaro", Target::Chiaro),
    ("ntmdt", Target::Ntmdt),
    ("igor", Target::Igor),
    ("tab", Target::Tab),
    ("hdf5", Target::Hdf5),
    ("csv_curve", Target::CsvCurve),
    ("any_file", Target::AnyFile),
    ("nanoscope", Target::Nanoscope),
    ("park", Target::Park),
];

/// A fuzz target.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// JSON segment messages (split at [`SEPARATOR`]), assembled into curves.
    SegmentJson,
    /// CBOR segment messages (split at [`SEPARATOR`]), assembled into curves.
    SegmentCbor,
    /// `formats::jpk::read`; unpacked inputs become a stored zip.
    Jpk,
    /// `formats::afm_workshop::read` on a single-curve CSV.
    AfmWorkshop,
    /// `formats::afm_workshop::read` on a zipped map (unpacked or `PK`).
    AfmWorkshopZip,
    /// `formats::chiaro::read` (text, or zip when unpacked or `PK`).
    Chiaro,
    /// `formats::ntmdt::read`.
    Ntmdt,
    /// `formats::igor::read`.
    Igor,
    /// `formats::tab::read`.
    Tab,
    /// `formats::hdf5::read` (afmformats' HDF5 export).
    Hdf5,
    /// `formats::csv::read`.
    CsvCurve,
    /// `formats::nanoscope::read` (Bruker NanoScope force files).
    Nanoscope,
    /// `formats::park::read` (Park Systems spectroscopy TIFF).
    Park,
    /// `formats::read_bytes`: the first byte picks the file name's suffix,
    /// the rest is the content (detection by content for `.csv`, `.txt`,
    /// `.zip`).
    AnyFile,
}

/// Separates messages in a segment input.
pub const SEPARATOR: &[u8] = b"\xffSEG";
/// Starts each member of an unpacked archive: `MEMBER name \n content`.
pub const MEMBER: &[u8] = b"\xffFILE ";
/// Suffixes [`Target::AnyFile`] picks from (first byte modulo the count).
pub const SUFFIXES: [&str; 11] = [
    ".jpk-force",
    ".jpk-force-map",
    ".jpk-qi-data",
    ".csv",
    ".txt",
    ".tsv",
    ".zip",
    ".tab",
    ".ibw",
    ".jpk-qi-series",
    ".unknown",
];
/// Most curves of one input sent through preprocessing.
const MAX_CURVES: usize = 16;
/// Most messages of one segment input.
const MAX_MESSAGES: usize = 16;

/// Runs `target` on `data`. Returns how many curves reached
/// preprocessing (for tests); panics only if the library does.
pub fn run(target: Target, data: &[u8]) -> usize {
    match target {
        Target::SegmentJson => segments(data, WireEncoding::Json),
        Target::SegmentCbor => segments(data, WireEncoding::Cbor),
        Target::Jpk => file(data, "fuzz.jpk-force", formats::jpk::read, true),
        Target::AfmWorkshop => file(data, "fuzz.csv", formats::afm_workshop::read, false),
        Target::AfmWorkshopZip => file(data, "fuzz.zip", formats::afm_workshop::read, true),
        Target::Chiaro => file(data, "fuzz.txt", formats::chiaro::read, true),
        Target::Ntmdt => file(data, "fuzz.txt", formats::ntmdt::read, false),
        Target::Igor => file(
            &fix_igor_checksum(data),
            "fuzz.ibw",
            formats::igor::read,
            false,
        ),
        Target::Tab => file(data, "fuzz.tab", formats::tab::read, false),
        Target::Hdf5 => file(data, "fuzz.h5", formats::hdf5::read, false),
        Target::CsvCurve => file(data, "fuzz.csv", formats::csv::read, false),
        Target::Nanoscope => file(data, "fuzz.spm", formats::nanoscope::read, false),
        Target::Park => file(data, "fuzz.tiff", formats::park::read, false),
        Target::AnyFile => {
            let Some((&pick, rest)) = data.split_first() else {
                return 0;
            };
            let name = format!("fuzz{}", SUFFIXES[usize::from(pick) % SUFFIXES.len()]);
            file(rest, &name, formats::read_bytes, true)
        }
    }
}

type Reader = fn(&str, &[u8], &ReadOptions) -> Result<Vec<Curve>, FormatError>;

/// Reads with the file's own calibration; when some is missing, again
/// with a user calibration (the path `--spring-constant` takes).
fn file(data: &[u8], name: &str, read: Reader, zipped: bool) -> usize {
    let packed;
    let bytes = match zipped.then(|| unpack(data)).flatten() {
        Some(members) => {
            packed = pack_zip(&members);
            &packed[..]
        }
        None => data,
    };
    let result = match read(name, bytes, &ReadOptions::default()) {
        Err(FormatError::MissingMetadata { .. }) => read(
            name,
            bytes,
            &ReadOptions {
                spring_constant: Some(0.05),
                sensitivity: Some(5e-8),
            },
        ),
        other => other,
    };
    match result {
        Ok(curves) => {
            let n = curves.len().min(MAX_CURVES);
            for curve in &curves[..n] {
                preprocess_both(curve, data.len());
            }
            n
        }
        Err(e) => {
            // Formatting the error is part of the contract (it names the file).
            let _ = e.to_string();
            0
        }
    }
}

/// Decodes each message, feeds it to an [`Assembler`] (the daemon's
/// segments → curve step) and preprocesses every curve it yields, and the
/// message alone as a one-segment curve. Also re-encodes every decoded
/// message in both encodings and decodes it again.
fn segments(data: &[u8], enc: WireEncoding) -> usize {
    let mut assembler = Assembler::default();
    let mut curves = 0;
    for part in split(data, SEPARATOR).into_iter().take(MAX_MESSAGES) {
        let msg = match SegmentMsg::decode(part, enc) {
            Ok(m) => m,
            Err(e) => {
                let _ = (e.to_string(), e.code());
                continue;
            }
        };
        for other in [WireEncoding::Json, WireEncoding::Cbor] {
            let _ = SegmentMsg::decode(&msg.encode(other), other);
        }
        let (assembled, _notices) = assembler.accept(&msg);
        if let Assembled::Approach(c) | Assembled::Complete(c) = assembled {
            preprocess_both(&c, data.len());
            curves += 1;
        }
        let mut meta = Metadata::default();
        msg.apply_metadata(&mut meta);
        let single = Curve {
            source: msg.source.clone().unwrap_or_else(|| "fuzz".into()),
            index: usize::try_from(msg.curve_index).unwrap_or(usize::MAX),
            segments: vec![msg.to_segment()],
            meta,
        };
        preprocess_both(&single, data.len());
        curves += 1;
    }
    curves
}

fn preprocess_both(curve: &Curve, salt: usize) {
    let _ = preprocess(curve, &PreprocessOptions::default()).map_err(|e| e.to_string());
    let methods = ContactPointMethod::ALL;
    let variant = PreprocessOptions {
        split: SplitMode::TurningPoint,
        correct_tilt: true,
        contact_point_method: methods[salt % methods.len()],
        range: if salt.is_multiple_of(2) {
            FitRange::RelativeToContact {
                min: -2e-6,
                max: 1e-6,
            }
        } else {
            FitRange::Absolute {
                min: -1e-6,
                max: 1e-6,
            }
        },
        ..PreprocessOptions::default()
    };
    let _ = preprocess(curve, &variant).map_err(|e| e.to_string());
}

/// `data` with the Igor header checksum (bytes 2..4) set so the 384
/// header bytes sum to 0, so mutations of the header fields get past the
/// check. Inputs too short or without the version-5 mark are unchanged.
pub fn fix_igor_checksum(data: &[u8]) -> Vec<u8> {
    const HEADERS: usize = 384;
    let mut v = data.to_vec();
    let little = match v.get(..2) {
        Some([5, 0]) => true,
        Some([0, 5]) => false,
        _ => return v,
    };
    if v.len() < HEADERS {
        return v;
    }
    v[2] = 0;
    v[3] = 0;
    let word = |c: &[u8]| {
        if little {
            u16::from_le_bytes([c[0], c[1]])
        } else {
            u16::from_be_bytes([c[0], c[1]])
        }
    };
    let sum = v[..HEADERS]
        .chunks_exact(2)
        .map(word)
        .fold(0u16, u16::wrapping_add);
    let fix = 0u16.wrapping_sub(sum);
    let bytes = if little {
        fix.to_le_bytes()
    } else {
        fix.to_be_bytes()
    };
    v[2..4].copy_from_slice(&bytes);
    v
}

/// `data` cut at every `sep` (the separators dropped).
pub fn split<'a>(data: &'a [u8], sep: &[u8]) -> Vec<&'a [u8]> {
    let mut parts = Vec::new();
    let mut rest = data;
    while let Some(i) = find(rest, sep) {
        parts.push(&rest[..i]);
        rest = &rest[i + sep.len()..];
    }
    parts.push(rest);
    parts
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// The members of an unpacked archive (`MEMBER name\ncontent`, repeated),
/// or `None` when `data` does not start with [`MEMBER`].
pub fn unpack(data: &[u8]) -> Option<Vec<(String, &[u8])>> {
    let body = data.strip_prefix(MEMBER)?;
    Some(
        split(body, MEMBER)
            .into_iter()
            .map(|m| {
                let (name, content) = match m.iter().position(|&b| b == b'\n') {
                    Some(i) => (&m[..i], &m[i + 1..]),
                    None => (m, &m[m.len()..]),
                };
                (String::from_utf8_lossy(name).into_owned(), content)
            })
            .collect(),
    )
}

/// The inverse of [`unpack`] (for making seeds).
pub fn pack(members: &[(String, Vec<u8>)]) -> Vec<u8> {
    let mut out = Vec::new();
    for (name, content) in members {
        out.extend_from_slice(MEMBER);
        out.extend_from_slice(name.as_bytes());
        out.push(b'\n');
        out.extend_from_slice(content);
    }
    out
}

/// A stored (uncompressed) zip of `members`; a member the writer refuses
/// (duplicate name, …) is left out.
pub fn pack_zip(members: &[(String, &[u8])]) -> Vec<u8> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    for (name, content) in members {
        if zip.start_file(name.as_str(), options).is_ok() {
            let _ = zip.write_all(content);
        }
    }
    zip.finish().map(|c| c.into_inner()).unwrap_or_default()
}
