//! The lattice's neighbour table (MODEL.md §1), defined once for the engine and the world:
//! offset columns with vertical bonds, so the diagonal neighbours of column i lie half a row
//! up or down depending on the parity of i.

/// Dimensions and wrap of a lattice: all a neighbour look-up needs.
#[derive(Clone, Copy)]
pub(crate) struct Geo {
    pub(crate) w: usize,
    pub(crate) h: usize,
    pub(crate) periodic: bool,
    /// Column stride of the arrays indexed: `h` for the world's own, more in the support
    /// sweep's padded copy (`step::support`), which alone reads `s` (in `below` and the
    /// support input); every other index uses `h`.
    pub(crate) s: usize,
}

impl Geo {
    /// Neighbour of (i, j) in direction d, with periodic wrap; `None` off the lattice.
    #[inline(always)]
    pub(crate) fn nb(&self, i: usize, j: usize, d: usize) -> Option<(usize, usize)> {
        let odd = (i & 1) as isize;
        let (di, dj): (isize, isize) = match d {
            0 => (0, 1),
            1 => (1, odd),
            2 => (1, odd - 1),
            3 => (0, -1),
            4 => (-1, odd - 1),
            _ => (-1, odd),
        };
        let (mut ni, mut nj) = (i as isize + di, j as isize + dj);
        let (w, h) = (self.w as isize, self.h as isize);
        if ni < 0 || nj < 0 || ni >= w || nj >= h {
            if !self.periodic {
                return None;
            }
            // A neighbour is at most one step away: wrap without a division.
            ni += if ni < 0 {
                w
            } else if ni >= w {
                -w
            } else {
                0
            };
            nj += if nj < 0 {
                h
            } else if nj >= h {
                -h
            } else {
                0
            };
        }
        Some((ni as usize, nj as usize))
    }
    /// Lower neighbour for support and context: `Err(true)` off-lattice (counts as solid),
    /// `Err(false)` across the periodic seam below row 0 (counts as nothing).
    #[inline(always)]
    pub(crate) fn below(&self, i: usize, j: usize, d: usize) -> Result<usize, bool> {
        let odd = i & 1;
        let nj = j as isize - 1 + if d == 3 { 0 } else { odd as isize };
        if nj < 0 {
            return Err(!self.periodic);
        }
        let ni = match d {
            3 => i as isize,
            2 => i as isize + 1,
            _ => i as isize - 1,
        };
        let w = self.w as isize;
        let ni = if ni >= 0 && ni < w {
            ni
        } else if self.periodic {
            if ni < 0 { ni + w } else { ni - w }
        } else {
            return Err(true);
        };
        Ok(ni as usize * self.s + nj as usize)
    }
}
