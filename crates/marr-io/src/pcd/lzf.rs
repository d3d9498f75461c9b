//! LZF (liblzf, Marc Lehmann) as used by PCD's `binary_compressed`.
//!
//! The decompressor is written by hand (about 50 lines) rather than taken from the `lzf`
//! crate: that crate is marked deprecated, reports only `DataCorrupted` without a position,
//! and copies back-references byte by byte. This one reports the byte offset of the first
//! bad token, refuses back-references before the start of the output and output beyond the
//! size the PCD header announces, and copies non-overlapping references with `memcpy`.
//! The compressor is the `lzf` crate's (a faithful port of liblzf's `lzf_c.c`), with a
//! literal-only fallback when it declines to compress (incompressible or tiny input): a
//! stream of literal runs is valid LZF, so PCL and Open3D read it.

/// Longest literal run LZF encodes in one token.
const MAX_LITERAL: usize = 32;

/// Upper bound of decompressed bytes per compressed byte, used to refuse absurd size claims
/// before allocating: the longest token is a 3-byte back-reference (control byte with length
/// field 7, an extra length byte of up to 255, the low distance byte) copying 7 + 255 + 2 =
/// 264 bytes, so 88 per byte; literals (1 + k bytes for k) and 2-byte references (at most 8)
/// expand less.
pub(crate) const MAX_EXPANSION: u64 = 264 / 3;

/// A malformed LZF stream: the offset (in the compressed stream) of the token and what is
/// wrong with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct LzfError {
    /// Offset of the offending token in the compressed stream.
    pub offset: usize,
    /// Description.
    pub message: String,
}

fn err(offset: usize, message: String) -> LzfError {
    LzfError { offset, message }
}

/// Decompresses `input`, which must decode to exactly `expected_len` bytes.
pub(crate) fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, LzfError> {
    let mut out: Vec<u8> = Vec::with_capacity(expected_len);
    let mut i = 0usize;
    while let Some(&ctrl) = input.get(i) {
        let token = i;
        i += 1;
        let ctrl = ctrl as usize;
        if ctrl < MAX_LITERAL {
            let len = ctrl + 1;
            let lit = input.get(i..i + len).ok_or_else(|| {
                err(
                    token,
                    format!("literal run of {len} bytes runs past the end of the stream"),
                )
            })?;
            if out.len() + len > expected_len {
                return Err(err(
                    token,
                    format!("output exceeds the announced {expected_len} bytes"),
                ));
            }
            out.extend_from_slice(lit);
            i += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                let extra = input
                    .get(i)
                    .ok_or_else(|| err(token, "back-reference cut off".into()))?;
                len += *extra as usize;
                i += 1;
            }
            let lo = input
                .get(i)
                .ok_or_else(|| err(token, "back-reference cut off".into()))?;
            i += 1;
            let back = ((ctrl & 0x1f) << 8) + *lo as usize + 1;
            let len = len + 2;
            if back > out.len() {
                return Err(err(
                    token,
                    format!(
                        "back-reference {back} bytes behind output position {}",
                        out.len()
                    ),
                ));
            }
            if out.len() + len > expected_len {
                return Err(err(
                    token,
                    format!("output exceeds the announced {expected_len} bytes"),
                ));
            }
            // Overlapping references repeat the last `back` bytes; copy in growing chunks.
            let mut src = out.len() - back;
            let mut remaining = len;
            while remaining > 0 {
                let take = remaining.min(out.len() - src);
                out.extend_from_within(src..src + take);
                src += take;
                remaining -= take;
            }
        }
    }
    if out.len() != expected_len {
        return Err(err(
            input.len(),
            format!(
                "stream decodes to {} bytes, the header announces {expected_len}",
                out.len()
            ),
        ));
    }
    Ok(out)
}

/// Compresses `data` into an LZF stream (never fails; incompressible data becomes literal
/// runs).
pub(crate) fn compress(data: &[u8]) -> Vec<u8> {
    if data.is_empty() {
        return Vec::new();
    }
    match lzf::compress(data) {
        Ok(c) => c,
        Err(_) => {
            let mut out = Vec::with_capacity(data.len() + data.len() / MAX_LITERAL + 1);
            for chunk in data.chunks(MAX_LITERAL) {
                out.push((chunk.len() - 1) as u8);
                out.extend_from_slice(chunk);
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_compressible_and_not() {
        let a: Vec<u8> = (0..10_000u32).map(|i| (i % 7) as u8).collect();
        let c = compress(&a);
        assert!(
            c.len() < a.len() / 4,
            "periodic data must compress: {} bytes",
            c.len()
        );
        assert_eq!(decompress(&c, a.len()).unwrap(), a);
        let b: Vec<u8> = (0..100u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
            .collect();
        assert_eq!(decompress(&compress(&b), b.len()).unwrap(), b);
        assert_eq!(decompress(&compress(&[7]), 1).unwrap(), vec![7]);
    }

    #[test]
    fn overlapping_reference_repeats() {
        // literal "ab", then a back-reference of distance 2 and length 5 + 2 = 7
        let s = [1, b'a', b'b', 5 << 5, 1];
        assert_eq!(decompress(&s, 9).unwrap(), b"ababababa".to_vec());
    }

    #[test]
    fn rejects_bad_streams() {
        // back-reference before the start
        let e = decompress(&[0, b'a', 0x20, 5], 10).unwrap_err();
        assert_eq!(e.offset, 2, "{e:?}");
        // wrong size
        assert!(decompress(&[1, b'a', b'b'], 3).is_err());
        assert!(decompress(&[1, b'a', b'b'], 1).is_err());
        // literal past the end
        assert_eq!(decompress(&[5, 1, 2], 6).unwrap_err().offset, 0);
    }
}
