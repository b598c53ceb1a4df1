//! Which unknowns a computation moves and which it holds at their value.
//!
//! One type serves every place that needs the answer: the model file's declared `fixed` list,
//! the solver's options, the identifiability analysis's choice, the solve's summary, the
//! uncertainty figures and the reports. Indices are flat indices into the unknowns of a problem
//! (the model's parameters first, see [`crate::measure::unknowns`]).

use serde::Serialize;

/// A free/fixed flag per unknown. Serialised as the list of free flags.
#[derive(Clone, Debug, Default, PartialEq, Eq, Hash, Serialize)]
#[serde(transparent)]
pub struct FreeSet {
    free: Vec<bool>,
}

impl FreeSet {
    /// `n` unknowns, every one free.
    pub fn all_free(n: usize) -> FreeSet {
        FreeSet {
            free: vec![true; n],
        }
    }

    /// From a mask with `true` for a free unknown.
    pub fn from_free_mask(free: &[bool]) -> FreeSet {
        FreeSet {
            free: free.to_vec(),
        }
    }

    /// `n` unknowns, free except those at `fixed` (indices at or past `n` are ignored).
    pub fn all_free_except(n: usize, fixed: &[usize]) -> FreeSet {
        let mut s = FreeSet::all_free(n);
        for &i in fixed {
            if i < n {
                s.free[i] = false;
            }
        }
        s
    }

    /// Number of unknowns the set covers.
    pub fn len(&self) -> usize {
        self.free.len()
    }
    pub fn is_empty(&self) -> bool {
        self.free.is_empty()
    }
    pub fn is_free(&self, i: usize) -> bool {
        self.free[i]
    }
    pub fn is_fixed(&self, i: usize) -> bool {
        !self.free[i]
    }
    /// Holds unknown `i` at its value.
    pub fn fix(&mut self, i: usize) {
        self.free[i] = false;
    }
    /// Lets unknown `i` move.
    pub fn release(&mut self, i: usize) {
        self.free[i] = true;
    }
    pub fn set_free(&mut self, i: usize, free: bool) {
        self.free[i] = free;
    }
    /// `true` for each free unknown.
    pub fn free_mask(&self) -> &[bool] {
        &self.free
    }
    pub fn n_free(&self) -> usize {
        self.free.iter().filter(|&&f| f).count()
    }
    pub fn n_fixed(&self) -> usize {
        self.len() - self.n_free()
    }
    /// Flat indices of the free unknowns, ascending.
    pub fn free_indices(&self) -> Vec<usize> {
        (0..self.len()).filter(|&i| self.free[i]).collect()
    }
    /// Flat indices of the fixed unknowns, ascending.
    pub fn fixed_indices(&self) -> Vec<usize> {
        (0..self.len()).filter(|&i| !self.free[i]).collect()
    }
    /// The same flags for the first `n` unknowns, new ones (past the current length) free.
    pub fn resized(&self, n: usize) -> FreeSet {
        let mut free = self.free.clone();
        free.resize(n, true);
        FreeSet { free }
    }
}
