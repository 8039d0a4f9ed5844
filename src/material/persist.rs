//! The versioned save envelope around [`MaterialPoint::save_payload`](super::MaterialPoint::save_payload).
//!
//! Layout (all integers little-endian):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `b"GRAINMAT"` |
//! | 8 | 4 | envelope format version ([`FORMAT_VERSION`]) |
//! | 12 | 4 | ABI version of the writer ([`ABI_VERSION`], `major*10000 + minor*100 + patch`) |
//! | 16 | 2 | length `L` of the law name |
//! | 18 | L | law name (UTF-8, e.g. `linear_elastic`) |
//! | 18+L | 8 | payload length `N` |
//! | 26+L | N | payload (law-specific) |
//! | 26+L+N | 4 | FNV-1a 32-bit checksum of all preceding bytes |
//!
//! A buffer is accepted only if the magic, lengths and checksum are right ([`ErrorKind::CorruptData`]
//! otherwise), its format version equals [`FORMAT_VERSION`] and its writer's ABI version is
//! compatible with this library's ([`ErrorKind::VersionMismatch`] otherwise; compatible means same
//! major version, and for 0.x also the same minor version, and not newer than this library),
//! and it names the law of the model loading it ([`ErrorKind::VersionMismatch`] otherwise).

use crate::error::{ErrorKind, GmError, GmResult};

/// The 8 magic bytes that start every saved point.
pub const MAGIC: [u8; 8] = *b"GRAINMAT";
/// Version of the envelope layout above.
pub const FORMAT_VERSION: u32 = 1;

const fn parse_u32(s: &str) -> u32 {
    let b = s.as_bytes();
    let mut i = 0;
    let mut v = 0u32;
    while i < b.len() {
        v = v * 10 + (b[i] - b'0') as u32;
        i += 1;
    }
    v
}

/// Crate major version (from Cargo.toml).
pub const VERSION_MAJOR: u32 = parse_u32(env!("CARGO_PKG_VERSION_MAJOR"));
/// Crate minor version (from Cargo.toml).
pub const VERSION_MINOR: u32 = parse_u32(env!("CARGO_PKG_VERSION_MINOR"));
/// Crate patch version (from Cargo.toml).
pub const VERSION_PATCH: u32 = parse_u32(env!("CARGO_PKG_VERSION_PATCH"));
/// ABI version `major*10000 + minor*100 + patch`, derived from Cargo.toml.
pub const ABI_VERSION: u32 = VERSION_MAJOR * 10000 + VERSION_MINOR * 100 + VERSION_PATCH;

/// FNV-1a, 32 bit.
pub fn fnv1a32(bytes: &[u8]) -> u32 {
    let mut h: u32 = 0x811c_9dc5;
    for &b in bytes {
        h ^= b as u32;
        h = h.wrapping_mul(0x0100_0193);
    }
    h
}

/// Wrap a law payload into the envelope.
pub fn seal(law: &str, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(30 + law.len() + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&ABI_VERSION.to_le_bytes());
    out.extend_from_slice(&(law.len() as u16).to_le_bytes());
    out.extend_from_slice(law.as_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    let c = fnv1a32(&out);
    out.extend_from_slice(&c.to_le_bytes());
    out
}

fn corrupt(msg: impl Into<String>) -> GmError {
    GmError::new(ErrorKind::CorruptData, msg)
}

fn abi_compatible(saved: u32) -> bool {
    let (maj, min) = (saved / 10000, (saved / 100) % 100);
    let same = if VERSION_MAJOR == 0 {
        maj == 0 && min == VERSION_MINOR
    } else {
        maj == VERSION_MAJOR
    };
    same && saved <= ABI_VERSION
}

fn take<'a>(buf: &'a [u8], at: &mut usize, n: usize, what: &str) -> GmResult<&'a [u8]> {
    let end = at
        .checked_add(n)
        .filter(|&e| e <= buf.len())
        .ok_or_else(|| {
            corrupt(format!(
                "saved point truncated: {} bytes, the {what} needs bytes {}..{}",
                buf.len(),
                *at,
                at.saturating_add(n)
            ))
        })?;
    let s = &buf[*at..end];
    *at = end;
    Ok(s)
}

/// Check the envelope and return the payload. `law` is the law of the model that loads it.
pub fn open<'a>(buf: &'a [u8], law: &str) -> GmResult<&'a [u8]> {
    let mut at = 0;
    let magic = take(buf, &mut at, 8, "magic")?;
    if magic != MAGIC {
        return Err(corrupt(
            "not a saved grainmat point (bad magic bytes; expected \"GRAINMAT\")",
        ));
    }
    let fv = u32::from_le_bytes(take(buf, &mut at, 4, "format version")?.try_into().unwrap());
    if fv != FORMAT_VERSION {
        return Err(GmError::new(
            ErrorKind::VersionMismatch,
            format!("saved point has envelope format version {fv}, this library reads version {FORMAT_VERSION}"),
        ));
    }
    let abi = u32::from_le_bytes(take(buf, &mut at, 4, "ABI version")?.try_into().unwrap());
    let ln = u16::from_le_bytes(
        take(buf, &mut at, 2, "law name length")?
            .try_into()
            .unwrap(),
    );
    let name = take(buf, &mut at, ln as usize, "law name")?;
    let n = u64::from_le_bytes(take(buf, &mut at, 8, "payload length")?.try_into().unwrap());
    let n = usize::try_from(n).map_err(|_| corrupt("saved point payload length overflows"))?;
    let payload_at = at;
    take(buf, &mut at, n, "payload")?;
    let body_end = at;
    let stored = u32::from_le_bytes(take(buf, &mut at, 4, "checksum")?.try_into().unwrap());
    if at != buf.len() {
        return Err(corrupt(format!(
            "saved point has {} trailing bytes after the checksum",
            buf.len() - at
        )));
    }
    let actual = fnv1a32(&buf[..body_end]);
    if stored != actual {
        return Err(corrupt(format!(
            "saved point checksum mismatch (stored {stored:#010x}, computed {actual:#010x}): the buffer is damaged"
        )));
    }
    if !abi_compatible(abi) {
        return Err(GmError::new(
            ErrorKind::VersionMismatch,
            format!(
                "saved point was written by grainmat ABI {abi}, incompatible with this library's ABI {ABI_VERSION}"
            ),
        ));
    }
    let name =
        std::str::from_utf8(name).map_err(|_| corrupt("saved point law name is not UTF-8"))?;
    if name != law {
        return Err(GmError::new(
            ErrorKind::VersionMismatch,
            format!("saved point is of law \"{name}\", the model loading it is \"{law}\""),
        ));
    }
    Ok(&buf[payload_at..payload_at + n])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_every_refusal() {
        let payload = [1u8, 2, 3, 4, 5];
        let b = seal("linear_elastic", &payload);
        assert_eq!(open(&b, "linear_elastic").unwrap(), &payload);
        // Wrong law.
        let e = open(&b, "drucker_prager").unwrap_err();
        assert_eq!(e.kind, ErrorKind::VersionMismatch);
        assert!(e.message.contains("linear_elastic"));
        // Every truncation is refused as corrupt.
        for n in 0..b.len() {
            assert_eq!(
                open(&b[..n], "linear_elastic").unwrap_err().kind,
                ErrorKind::CorruptData
            );
        }
        // Every single flipped bit is refused.
        for i in 0..b.len() {
            let mut c = b.clone();
            c[i] ^= 0x10;
            let e = open(&c, "linear_elastic").unwrap_err();
            assert!(
                matches!(e.kind, ErrorKind::CorruptData | ErrorKind::VersionMismatch),
                "byte {i}: {e}"
            );
        }
        // Wrong format version / ABI version with a valid checksum.
        let mut c = b.clone();
        c[8] = 2;
        assert_eq!(
            open(&c, "linear_elastic").unwrap_err().kind,
            ErrorKind::VersionMismatch
        );
        let mut c = b[..b.len() - 4].to_vec();
        c[12..16].copy_from_slice(&(ABI_VERSION + 10000).to_le_bytes());
        let s = fnv1a32(&c);
        c.extend_from_slice(&s.to_le_bytes());
        let e = open(&c, "linear_elastic").unwrap_err();
        assert_eq!(e.kind, ErrorKind::VersionMismatch, "{e}");
        // Trailing garbage.
        let mut c = b.clone();
        c.push(0);
        assert_eq!(
            open(&c, "linear_elastic").unwrap_err().kind,
            ErrorKind::CorruptData
        );
    }

    #[test]
    fn abi_version_follows_cargo() {
        assert_eq!(
            format!("{VERSION_MAJOR}.{VERSION_MINOR}.{VERSION_PATCH}"),
            env!("CARGO_PKG_VERSION")
        );
    }
}
