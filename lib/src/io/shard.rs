//! A shard of a run's work: `i/n`, the i-th of n contiguous, balanced slices of the rows
//! `0..total` (issue 13 item 3). The first `total % n` shards take one row more, so the slices of
//! `0/n` … `(n-1)/n` concatenated in order are `0..total` exactly, and the split depends on
//! nothing but `total` and `n`.

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::str::FromStr;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// Which slice, 0-based: `0 <= index < count`.
    pub index: usize,
    /// How many slices the work is cut into, at least 1.
    pub count: usize,
}

impl Shard {
    /// The whole work as one shard, `0/1`.
    pub const WHOLE: Shard = Shard { index: 0, count: 1 };

    /// `index/count`, refused unless `count >= 1` and `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Shard> {
        if count == 0 {
            return Err(Error::setting("shard", format!("{index}/{count}: the number of shards must be at least 1")));
        }
        if index >= count {
            return Err(Error::setting(
                "shard",
                format!("{index}/{count}: the shard index must be below the number of shards (0 to {})", count - 1),
            ));
        }
        Ok(Shard { index, count })
    }

    /// The rows of `0..total` that this shard covers.
    pub fn range(&self, total: usize) -> Range<usize> {
        let (n, i) = (self.count, self.index);
        let base = total / n;
        let extra = total % n;
        let start = i * base + i.min(extra);
        let len = base + usize::from(i < extra);
        start..start + len
    }
}

impl Shard {
    /// [`Self::range`], refused where it is empty (more shards than rows): the error says
    /// "i/n: no `unit` (`total` `items` in n shards)", e.g. "no rows (5 positions in 8 shards)".
    pub fn nonempty_range(&self, total: usize, unit: &str, items: &str) -> Result<Range<usize>> {
        let range = self.range(total);
        if range.is_empty() {
            return Err(Error::setting(
                "shard",
                format!("{self}: no {unit} ({total} {items} in {} shards)", self.count),
            ));
        }
        Ok(range)
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = Error;

    /// Parses `i/n`, e.g. `0/4`.
    fn from_str(s: &str) -> Result<Shard> {
        let bad = || Error::setting("shard", format!("{s:?}: expected i/n with 0 <= i < n, e.g. 0/4"));
        let (i, n) = s.trim().split_once('/').ok_or_else(bad)?;
        let i: usize = i.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        Shard::new(i, n)
    }
}

/// Joins `parts`, each an (N_i, C) float32 `.npy` (e.g. rpnn-predict's output of one shard's
/// stencils), the shards `0/n … (n−1)/n` of a run over `total` rows, into one (total, C) array at
/// `output`, rows in the order given, written atomically. Part i must hold exactly the
/// `Shard::range(total)` rows of shard i/n (n = the number of parts), so missing, extra or foreign
/// shards are refused; parts of equal length cannot be told apart, so their order is the caller's.
/// A part that is not 2-D float32, or whose C differs from the first part's, is refused naming the
/// file, and nothing is written. Returns the merged shape (rows, columns).
pub fn merge_plain_shards(parts: &[PathBuf], total: usize, output: &Path) -> Result<(usize, usize)> {
    let Some(first) = parts.first() else {
        return Err(Error::invalid("no shards to merge"));
    };
    let count = parts.len();
    let mut columns = None;
    let (mut rows, mut data) = (0usize, Vec::new());
    for (index, part) in parts.iter().enumerate() {
        let a = crate::io::npy::read_array::<f32>(part)?;
        let [n, c] = a.shape[..] else {
            return Err(Error::format(part, format!("shape {:?}: expected (N, C)", a.shape)));
        };
        let expected = Shard { index, count }.range(total).len();
        if n != expected {
            return Err(Error::format(
                part,
                format!(
                    "{n} rows, but shard {index}/{count} of {total} rows has {expected}: \
                     not the shards 0/{count} … {}/{count} of this run, in order",
                    count - 1
                ),
            ));
        }
        match columns {
            None => columns = Some(c),
            Some(c0) if c0 != c => {
                return Err(Error::format(
                    part,
                    format!("{c} columns, but the first shard {} has {c0}", first.display()),
                ));
            }
            Some(_) => {}
        }
        rows += n;
        data.extend_from_slice(&a.data);
    }
    let columns = columns.expect("at least one shard");
    crate::io::npy::write_array(output, &[rows, columns], &data)?;
    Ok((rows, columns))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_refuse_what_is_out_of_range() {
        assert_eq!("2/5".parse::<Shard>().unwrap(), Shard { index: 2, count: 5 });
        assert_eq!("0/1".parse::<Shard>().unwrap(), Shard::WHOLE);
        assert_eq!(Shard { index: 3, count: 8 }.to_string(), "3/8");
        for (spec, needle) in [
            ("5/5", "the shard index must be below the number of shards (0 to 4)"),
            ("0/0", "the number of shards must be at least 1"),
            ("-1/3", "expected i/n"),
            ("3", "expected i/n"),
            ("a/b", "expected i/n"),
            ("1/2/3", "expected i/n"),
        ] {
            let err = spec.parse::<Shard>().unwrap_err().to_string();
            assert!(err.contains(needle), "{spec}: {err}");
            assert!(err.starts_with("shard: "), "{err}");
        }
    }

    #[test]
    fn plain_shards_concatenate_and_refuse_other_columns_or_dtypes() {
        let dir = tempfile::tempdir().unwrap();
        let p = |n: &str| dir.path().join(n);
        crate::io::npy::write_array(&p("a.npy"), &[2, 3], &[1f32, 2., 3., 4., 5., 6.]).unwrap();
        crate::io::npy::write_array(&p("b.npy"), &[1, 3], &[7f32, 8., 9.]).unwrap();
        crate::io::npy::write_array(&p("c.npy"), &[1, 2], &[7f32, 8.]).unwrap();
        crate::io::npy::write_array(&p("d.npy"), &[1, 3], &[7i32, 8, 9]).unwrap();
        assert_eq!(merge_plain_shards(&[p("a.npy"), p("b.npy")], 3, &p("m.npy")).unwrap(), (3, 3));
        let m = crate::io::npy::read_array::<f32>(&p("m.npy")).unwrap();
        assert_eq!((m.shape, m.data), (vec![3, 3], (1..=9).map(|v| v as f32).collect::<Vec<_>>()));
        for bad in ["c.npy", "d.npy"] {
            let err = merge_plain_shards(&[p("a.npy"), p(bad)], 3, &p("x.npy")).unwrap_err().to_string();
            assert!(err.contains(bad), "{err}");
            assert!(!p("x.npy").exists());
        }
        // Shards that do not cover the rows: one missing, one too many, the wrong order.
        for (parts, total, bad) in [
            (vec![p("a.npy")], 3, "a.npy"),
            (vec![p("a.npy"), p("b.npy"), p("b.npy")], 3, "a.npy"),
            (vec![p("b.npy"), p("a.npy")], 3, "b.npy"),
        ] {
            let err = merge_plain_shards(&parts, total, &p("x.npy")).unwrap_err().to_string();
            assert!(err.contains(bad) && err.contains("rows"), "{err}");
            assert!(!p("x.npy").exists());
        }
    }

    #[test]
    fn the_ranges_are_contiguous_balanced_and_cover_the_rows() {
        for total in [0usize, 1, 2, 7, 10, 38_744] {
            for count in 1..=9 {
                let ranges: Vec<_> = (0..count).map(|i| Shard::new(i, count).unwrap().range(total)).collect();
                assert_eq!(ranges[0].start, 0);
                assert_eq!(ranges[count - 1].end, total);
                for w in ranges.windows(2) {
                    assert_eq!(w[0].end, w[1].start);
                }
                for (i, r) in ranges.iter().enumerate() {
                    assert_eq!(r.len(), total / count + usize::from(i < total % count), "{i}/{count} of {total}");
                }
            }
        }
        assert_eq!(Shard::new(0, 3).unwrap().range(10), 0..4);
        assert_eq!(Shard::new(1, 3).unwrap().range(10), 4..7);
        assert_eq!(Shard::new(2, 3).unwrap().range(10), 7..10);
        assert_eq!(Shard::new(2, 3).unwrap().nonempty_range(10, "rows", "positions").unwrap(), 7..10);
        let err = Shard::new(5, 8).unwrap().nonempty_range(5, "rows", "positions").unwrap_err().to_string();
        assert!(err.contains("5/8: no rows (5 positions in 8 shards)"), "{err}");
    }
}
