//! LZF decompression (liblzf's format), as PCD's `binary_compressed` uses it.

pub(crate) fn decompress(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(expected);
    let mut i = 0;
    while i < input.len() {
        let ctrl = usize::from(input[i]);
        i += 1;
        if ctrl < 32 {
            // Literal run of ctrl + 1 bytes.
            let n = ctrl + 1;
            let lit = input
                .get(i..i + n)
                .ok_or("literal run past the end of the data")?;
            if out.len() + n > expected {
                return Err("decompresses to more than the stated size".into());
            }
            out.extend_from_slice(lit);
            i += n;
        } else {
            // Back reference: length (ctrl >> 5) + 2, plus an extra byte when 7.
            let mut len = ctrl >> 5;
            if len == 7 {
                len += usize::from(*input.get(i).ok_or("truncated back reference")?);
                i += 1;
            }
            len += 2;
            let low = usize::from(*input.get(i).ok_or("truncated back reference")?);
            i += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            if back > out.len() {
                return Err("back reference before the start of the data".into());
            }
            if out.len() + len > expected {
                return Err("decompresses to more than the stated size".into());
            }
            let start = out.len() - back;
            for k in 0..len {
                let b = out[start + k];
                out.push(b);
            }
        }
    }
    if out.len() != expected {
        return Err(format!(
            "decompresses to {} bytes, the header says {expected}",
            out.len()
        ));
    }
    Ok(out)
}

/// A simple LZF compressor (hash of 3-byte sequences), for writing test files.
#[cfg(test)]
pub(crate) fn compress(input: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    let mut lit: Vec<u8> = Vec::new();
    let mut table = vec![usize::MAX; 1 << 14];
    let flush = |lit: &mut Vec<u8>, out: &mut Vec<u8>| {
        for chunk in lit.chunks(32) {
            out.push((chunk.len() - 1) as u8);
            out.extend_from_slice(chunk);
        }
        lit.clear();
    };
    let mut i = 0;
    while i < input.len() {
        if i + 2 < input.len() {
            let h = ((usize::from(input[i]) << 8 | usize::from(input[i + 1])) << 4
                ^ usize::from(input[i + 2]))
                & ((1 << 14) - 1);
            let cand = table[h];
            table[h] = i;
            if cand != usize::MAX && i - cand <= 8192 && input[cand..cand + 3] == input[i..i + 3] {
                let mut len = 3;
                while i + len < input.len() && len < 264 && input[cand + len] == input[i + len] {
                    len += 1;
                }
                flush(&mut lit, &mut out);
                let off = i - cand - 1;
                let l = len - 2;
                if l < 7 {
                    out.push(((l << 5) | (off >> 8)) as u8);
                } else {
                    out.push(((7 << 5) | (off >> 8)) as u8);
                    out.push((l - 7) as u8);
                }
                out.push((off & 0xff) as u8);
                i += len;
                continue;
            }
        }
        lit.push(input[i]);
        i += 1;
    }
    flush(&mut lit, &mut out);
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn round_trip() {
        let data: Vec<u8> = (0..5000u32)
            .flat_map(|i| ((i / 7) as f32).to_le_bytes())
            .collect();
        let c = super::compress(&data);
        assert!(c.len() < data.len());
        assert_eq!(super::decompress(&c, data.len()).unwrap(), data);
        assert!(super::decompress(&c[..c.len() - 3], data.len()).is_err());
    }
}
