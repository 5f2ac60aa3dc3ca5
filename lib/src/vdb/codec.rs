//! Decoders for the compressed value blocks of OpenVDB files, each writing into an output of the
//! exact size the block must have (so a mutated block can neither allocate nor write more):
//!
//! - zip: a zlib stream (OpenVDB's `unzipFromStream`), inflated with a bound;
//! - Blosc 1 (OpenVDB's `bloscFromStream`, its default compression): the 16-byte Blosc header,
//!   the block starts, per block one or `typesize` split streams, each LZ4 (what OpenVDB writes) or
//!   zlib, stored raw where they did not shrink, then byte-unshuffled. Blosc's other codecs
//!   (BloscLZ, Snappy, Zstd) and its bit-shuffle filter are refused with an error;
//! - LZ4 raw blocks (the LZ4 block format), for Blosc.
//!
//! Errors are plain messages; the reader adds the file, grid and node.

use flate2::{Decompress, FlushDecompress, Status};

/// Inflates the zlib stream `src` into exactly `dst.len()` bytes.
pub(crate) fn inflate(z: &mut Decompress, src: &[u8], dst: &mut [u8]) -> Result<(), String> {
    let expected = dst.len() as u64;
    let corrupt = |e: flate2::DecompressError| format!("zip data is corrupt: {e}");
    z.reset(true);
    // One call that must finish the stream within `dst` (the fast path)...
    match z.decompress(src, dst, FlushDecompress::Finish).map_err(corrupt)? {
        Status::StreamEnd if z.total_out() == expected => return Ok(()),
        Status::StreamEnd => return Err(format!("zip data inflates to {} bytes, {expected} expected", z.total_out())),
        _ => {}
    }
    // ...or it did not: streaming again tells a stream that holds more from one that ends early.
    z.reset(true);
    let status = z.decompress(src, dst, FlushDecompress::None).map_err(corrupt)?;
    let out = z.total_out();
    if status == Status::StreamEnd && out == expected {
        return Ok(());
    }
    if status == Status::StreamEnd || out < expected {
        return Err(format!("zip data ends early (after {out} of {expected} bytes)"));
    }
    let rest = src.get(z.total_in() as usize..).unwrap_or_default();
    let mut extra = [0u8; 1];
    let status = z.decompress(rest, &mut extra, FlushDecompress::None).map_err(corrupt)?;
    if z.total_out() > out {
        Err(format!("zip data inflates to more than the {expected} bytes expected"))
    } else if status == Status::StreamEnd {
        Ok(())
    } else {
        Err(format!("zip data ends early (its checksum is missing after {out} bytes)"))
    }
}

/// Blosc 1 header flags.
const BLOSC_SHUFFLE: u8 = 0x01;
const BLOSC_MEMCPYED: u8 = 0x02;
const BLOSC_BITSHUFFLE: u8 = 0x04;
const BLOSC_DONT_SPLIT: u8 = 0x10;
const BLOSC_HEADER: usize = 16;
/// Blosc splits a block into `typesize` streams when `typesize` is at most this...
const BLOSC_MAX_SPLITS: usize = 16;
/// ...and the block holds at least this many values.
const BLOSC_MIN_BUFFERSIZE: usize = 128;

fn le_u32(b: &[u8], at: usize) -> Result<u32, String> {
    b.get(at..at + 4)
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
        .ok_or_else(|| format!("Blosc data ends early (at byte {at} of {})", b.len()))
}

/// Decodes the Blosc 1 chunk `src` into exactly `dst.len()` bytes.
pub(crate) fn blosc(z: &mut Decompress, src: &[u8], dst: &mut [u8], scratch: &mut Vec<u8>) -> Result<(), String> {
    if src.len() < BLOSC_HEADER {
        return Err(format!("Blosc chunk of {} bytes is shorter than its 16-byte header", src.len()));
    }
    let (version, flags, typesize) = (src[0], src[2], src[3] as usize);
    let nbytes = le_u32(src, 4)? as usize;
    let blocksize = le_u32(src, 8)? as usize;
    let cbytes = le_u32(src, 12)? as usize;
    if version == 0 || version > 2 {
        return Err(format!("Blosc format version {version} is not supported (only Blosc 1, versions 1 and 2)"));
    }
    if nbytes != dst.len() {
        return Err(format!("Blosc chunk holds {nbytes} bytes, {} expected", dst.len()));
    }
    if cbytes != src.len() {
        return Err(format!("Blosc chunk says it is {cbytes} bytes long, the block holds {}", src.len()));
    }
    if nbytes == 0 {
        return Ok(());
    }
    if flags & BLOSC_MEMCPYED != 0 {
        let raw = src
            .get(BLOSC_HEADER..BLOSC_HEADER + nbytes)
            .ok_or_else(|| format!("stored Blosc chunk of {} bytes cannot hold {nbytes} bytes", src.len()))?;
        dst.copy_from_slice(raw);
        return Ok(());
    }
    if flags & BLOSC_BITSHUFFLE != 0 && typesize > 1 {
        return Err("Blosc's bit-shuffle filter is not supported (OpenVDB writes byte shuffle)".into());
    }
    let codec = flags >> 5;
    if !matches!(codec, 1 | 3) {
        let name = ["BloscLZ", "LZ4", "Snappy", "zlib", "Zstd"].get(codec as usize).copied().unwrap_or("unknown");
        return Err(format!(
            "Blosc codec {codec} ({name}) is not supported: only LZ4 (OpenVDB's) and zlib; re-save with zip or Blosc LZ4"
        ));
    }
    if typesize == 0 || blocksize == 0 {
        return Err(format!("Blosc header has type size {typesize} and block size {blocksize}"));
    }
    let shuffle = flags & BLOSC_SHUFFLE != 0 && typesize > 1;
    let nblocks = nbytes.div_ceil(blocksize);
    let leftover = nbytes % blocksize;
    let starts_end = nblocks
        .checked_mul(4)
        .and_then(|n| n.checked_add(BLOSC_HEADER))
        .filter(|&e| e <= src.len())
        .ok_or_else(|| format!("Blosc chunk of {} bytes cannot hold the starts of {nblocks} blocks", src.len()))?;
    if shuffle {
        scratch.clear();
        scratch.resize(blocksize.min(nbytes), 0);
    }
    for j in 0..nblocks {
        let last_partial = j + 1 == nblocks && leftover > 0;
        let bsize = if last_partial { leftover } else { blocksize };
        let at = j * blocksize;
        let mut p = le_u32(src, BLOSC_HEADER + 4 * j)? as usize;
        if p < starts_end || p > src.len() {
            return Err(format!("Blosc block {j} starts at byte {p}, outside the chunk's data"));
        }
        let splits = if flags & BLOSC_DONT_SPLIT == 0
            && typesize <= BLOSC_MAX_SPLITS
            && bsize / typesize >= BLOSC_MIN_BUFFERSIZE
            && !last_partial
        {
            typesize
        } else {
            1
        };
        let stream = bsize / splits;
        if stream * splits != bsize {
            return Err(format!("Blosc block of {bsize} bytes does not split into {splits} streams"));
        }
        let out: &mut [u8] = if shuffle {
            &mut scratch[..bsize]
        } else {
            dst.get_mut(at..at + bsize).ok_or("Blosc blocks overrun the chunk")?
        };
        for s in 0..splits {
            let csize = le_u32(src, p)? as i32;
            p += 4;
            let data = usize::try_from(csize)
                .ok()
                .and_then(|n| src.get(p..p.checked_add(n)?))
                .ok_or_else(|| format!("Blosc stream of {csize} bytes overruns the chunk"))?;
            p += data.len();
            let part = &mut out[s * stream..(s + 1) * stream];
            if data.len() == stream {
                part.copy_from_slice(data);
            } else if codec == 1 {
                lz4_block(data, part)?;
            } else {
                inflate(z, data, part)?;
            }
        }
        if shuffle {
            let dest = dst.get_mut(at..at + bsize).ok_or("Blosc blocks overrun the chunk")?;
            unshuffle(&scratch[..bsize], typesize, dest);
        }
    }
    Ok(())
}

/// Blosc's byte unshuffle: byte j of value i was stored at j · (n / typesize) + i; a remainder of
/// fewer than `typesize` bytes is stored as it is.
fn unshuffle(src: &[u8], typesize: usize, dst: &mut [u8]) {
    let n = src.len() / typesize;
    for (j, plane) in src.chunks_exact(n.max(1)).take(typesize).enumerate() {
        if n == 0 {
            break;
        }
        for (i, &b) in plane.iter().enumerate() {
            dst[i * typesize + j] = b;
        }
    }
    let rest = n * typesize;
    dst[rest..].copy_from_slice(&src[rest..]);
}

/// Decodes one LZ4 block (the raw block format) into exactly `dst.len()` bytes.
pub(crate) fn lz4_block(src: &[u8], dst: &mut [u8]) -> Result<(), String> {
    let bad = |m: &str| format!("LZ4 data is corrupt: {m}");
    let (mut i, mut o) = (0usize, 0usize);
    let length = |i: &mut usize, mut n: usize| -> Result<usize, String> {
        if n == 15 {
            loop {
                let b = *src.get(*i).ok_or_else(|| bad("a length runs past the end"))?;
                *i += 1;
                n = n.checked_add(b as usize).ok_or_else(|| bad("a length overflows"))?;
                if b != 255 {
                    break;
                }
            }
        }
        Ok(n)
    };
    loop {
        let token = *src.get(i).ok_or_else(|| bad("it ends before its last literals"))?;
        i += 1;
        let literals = length(&mut i, (token >> 4) as usize)?;
        let from = src.get(i..i.saturating_add(literals)).ok_or_else(|| bad("literals run past the end"))?;
        let to =
            dst.get_mut(o..o.saturating_add(literals)).ok_or_else(|| bad("it decodes to more bytes than expected"))?;
        to.copy_from_slice(from);
        i += literals;
        o += literals;
        if i == src.len() {
            break;
        }
        let offset = src
            .get(i..i + 2)
            .map(|b| u16::from_le_bytes([b[0], b[1]]) as usize)
            .ok_or_else(|| bad("a match offset runs past the end"))?;
        i += 2;
        let len = length(&mut i, (token & 15) as usize)?.checked_add(4).ok_or_else(|| bad("a length overflows"))?;
        if offset == 0 || offset > o {
            return Err(bad(&format!("a match refers {offset} bytes back from byte {o}")));
        }
        let end = o
            .checked_add(len)
            .filter(|&e| e <= dst.len())
            .ok_or_else(|| bad("it decodes to more bytes than expected"))?;
        if offset >= len {
            dst.copy_within(o - offset..o - offset + len, o);
        } else {
            for k in o..end {
                dst[k] = dst[k - offset];
            }
        }
        o = end;
    }
    if o != dst.len() {
        return Err(format!("LZ4 data decodes to {o} bytes, {} expected", dst.len()));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zlib(data: &[u8]) -> Vec<u8> {
        use std::io::Write;
        let mut e = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(6));
        e.write_all(data).unwrap();
        e.finish().unwrap()
    }

    #[test]
    fn inflate_stops_at_the_expected_size() {
        let data: Vec<u8> = (0..2048u32).map(|i| (i % 7) as u8).collect();
        let z = zlib(&data);
        let mut d = Decompress::new(true);
        let mut out = vec![0u8; 2048];
        inflate(&mut d, &z, &mut out).unwrap();
        assert_eq!(out, data);
        // Fewer bytes expected than the stream holds; more; a truncated stream; garbage.
        let mut small = vec![0u8; 1000];
        let e = inflate(&mut d, &z, &mut small).unwrap_err();
        assert!(e.contains("more than"), "{e}");
        let mut big = vec![0u8; 4096];
        assert!(inflate(&mut d, &z, &mut big).unwrap_err().contains("2048 bytes"));
        assert!(inflate(&mut d, &z[..z.len() / 2], &mut out).is_err());
        assert!(inflate(&mut d, &[1, 2, 3, 4, 5], &mut out).is_err());
        // A zip bomb is cut at the bound.
        let bomb = zlib(&vec![0u8; 64 << 20]);
        let e = inflate(&mut d, &bomb, &mut out).unwrap_err();
        assert!(e.contains("more than"), "{e}");
    }

    #[test]
    fn lz4_literals_matches_and_overlaps() {
        // "abcabcabcabcX": 3 literals, a match of 9 at offset 3 (overlapping), then 1 literal.
        let block = [0x35, b'a', b'b', b'c', 3, 0, 0x10, b'X'];
        let mut out = [0u8; 13];
        lz4_block(&block, &mut out).unwrap();
        assert_eq!(&out, b"abcabcabcabcX");
        let mut short = [0u8; 12];
        assert!(lz4_block(&block, &mut short).is_err());
        let mut long = [0u8; 14];
        assert!(lz4_block(&block, &mut long).is_err());
        // An offset before the start, a truncated block, an empty one.
        assert!(lz4_block(&[0x35, b'a', b'b', b'c', 9, 0, 0x10, b'X'], &mut out).is_err());
        assert!(lz4_block(&block[..5], &mut out).is_err());
        assert!(lz4_block(&[], &mut out).is_err());
        // A long literal run (15 + 255 + 10 = 280 bytes).
        let mut long_run = vec![0xF0, 255, 10];
        long_run.extend((0..280).map(|i| i as u8));
        let mut out = vec![0u8; 280];
        lz4_block(&long_run, &mut out).unwrap();
        assert_eq!(out, (0..280).map(|i| i as u8).collect::<Vec<_>>());
    }

    /// A Blosc 1 chunk of one block with `typesize` split streams, each stored raw, shuffled.
    fn stored_blosc(data: &[u8], typesize: usize) -> Vec<u8> {
        let n = data.len();
        let mut shuffled = vec![0u8; n];
        let q = n / typesize;
        for i in 0..q {
            for j in 0..typesize {
                shuffled[j * q + i] = data[i * typesize + j];
            }
        }
        let mut out = vec![2, 1, BLOSC_SHUFFLE | (1 << 5), typesize as u8];
        out.extend((n as u32).to_le_bytes());
        out.extend((n as u32).to_le_bytes());
        out.extend([0; 4]);
        out.extend(20u32.to_le_bytes());
        for s in shuffled.chunks(q) {
            out.extend((s.len() as u32).to_le_bytes());
            out.extend(s);
        }
        let len = out.len() as u32;
        out[12..16].copy_from_slice(&len.to_le_bytes());
        out
    }

    #[test]
    fn blosc_split_shuffled_and_checked() {
        let data: Vec<u8> = (0..2048u32).map(|i| (i * 37 % 251) as u8).collect();
        let chunk = stored_blosc(&data, 4);
        let mut d = Decompress::new(true);
        let mut scratch = Vec::new();
        let mut out = vec![0u8; 2048];
        blosc(&mut d, &chunk, &mut out, &mut scratch).unwrap();
        assert_eq!(out, data);
        let mut wrong = vec![0u8; 1024];
        assert!(blosc(&mut d, &chunk, &mut wrong, &mut scratch).is_err());
        assert!(blosc(&mut d, &chunk[..chunk.len() - 1], &mut out, &mut scratch).is_err());
        let mut zstd = chunk.clone();
        zstd[2] = BLOSC_SHUFFLE | (4 << 5);
        assert!(blosc(&mut d, &zstd, &mut out, &mut scratch).unwrap_err().contains("Zstd"));
        let mut huge_start = chunk.clone();
        huge_start[16..20].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(blosc(&mut d, &huge_start, &mut out, &mut scratch).is_err());
        let mut huge_stream = chunk.clone();
        huge_stream[20..24].copy_from_slice(&0x7FFF_FFF0u32.to_le_bytes());
        assert!(blosc(&mut d, &huge_stream, &mut out, &mut scratch).is_err());
    }
}
