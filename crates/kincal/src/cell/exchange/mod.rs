//! Optimal choice of readings from a candidate pool: a greedy start, DETMAX-style exchanges and
//! then Fedorov-type ones on the Fisher information, by rank-one updates.
//!
//! Each candidate contributes the rows `X_i` (`k_i x P`, one per scalar residual) of the scaled,
//! weighted identification Jacobian; a design's information is `M = sum X_i^T X_i`. The
//! criteria (all in the scaled variables):
//! - **D**: maximise `log det M` (scale-invariant: any column scaling shifts it by a constant);
//! - **A**: minimise `tr M^-1`;
//! - **E**: maximise the smallest eigenvalue of `M`;
//! - **I**: minimise `tr(W M^-1)` for a given `W` (for `W = mean G^T G` over a workspace
//!   region, `G` the end-point position Jacobian, this is the predicted mean squared end-point
//!   error).
//!
//! The selector keeps `M^-1` and, for every candidate, `D_i = X_i M^-1 X_i^T` and (A, I)
//! `A_i = X_i M^-1 W M^-1 X_i^T` (`k_i x k_i`). Adding or removing one row `x` changes `M^-1`
//! by Sherman-Morrison, and every `D_i`, `A_i` by two dot products per row (`x_i . M^-1 x` and
//! `x_i . M^-1 W M^-1 x`), so a step costs `O(N P)`, not a refit. The gain of adding candidate
//! `i` is `log det(I + D_i)` (D) or `tr((I + D_i)^-1 A_i)` (A, I); the loss of removing it uses
//! `I - D_i`. E evaluates the best few candidates by first-order gain exactly (an eigen
//! decomposition each).
//!
//! The start is greedy on `M + ridge I` (a small ridge keeps `M^-1` finite while the design is
//! still rank-deficient); E starts from the D-greedy design. A DETMAX-style exchange adds a
//! candidate, then removes the member whose removal costs least (not the one just added); the
//! best few candidates to add are tried in turn, and the first pair that improves the criterion
//! is made. Where none does, Fedorov-type exchanges follow (D, A, I): the best of every swap of a
//! member for one of the 256 best candidates to add, each by its exact change, a rank-two update
//! `M + x_j x_j^T - x_i x_i^T` whose only new terms are `x_j . M^-1 x_i` and
//! `x_j . M^-1 W M^-1 x_i` (two matrix products for all pairs at once). They find better designs
//! than the first kind alone, whose steps are cheaper and so go first. The exchanges stop when
//! no swap improves the criterion. Seeded random starts, each exchanged to convergence, may find
//! a better design; the best is kept. Ties go to the lowest index, so the result depends only on
//! the inputs and the seed.

use nalgebra::{DMatrix, DVector};
use rand::RngExt;
use serde::Serialize;

use crate::random::rng_from_seed;
use small::{SWAP_MAX, dot, small_cholesky, small_lu_trace, small_trace_solve};

mod small;

/// A design criterion (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Criterion {
    D,
    A,
    E,
    I,
}

impl Criterion {
    /// `d`, `a`, `e` or `i`.
    pub fn parse(s: &str) -> Option<Criterion> {
        match s.to_ascii_lowercase().as_str() {
            "d" => Some(Criterion::D),
            "a" => Some(Criterion::A),
            "e" => Some(Criterion::E),
            "i" => Some(Criterion::I),
            _ => None,
        }
    }
}

/// The candidates' rows and groups (bar mountings: a group is one chuck/sphere pairing).
#[derive(Clone, Debug, PartialEq)]
pub struct CandidateRows {
    /// Number of columns `P`.
    pub dim: usize,
    /// All rows, row-major, `dim` per row, candidate after candidate.
    pub rows: Vec<f64>,
    /// Row range of candidate `i`: `starts[i]..starts[i + 1]`.
    pub starts: Vec<usize>,
    /// Group of each candidate (0 for all when there are no groups).
    pub groups: Vec<usize>,
}

impl CandidateRows {
    pub fn len(&self) -> usize {
        self.groups.len()
    }
    pub fn is_empty(&self) -> bool {
        self.groups.is_empty()
    }
    fn n_rows(&self, i: usize) -> usize {
        self.starts[i + 1] - self.starts[i]
    }
    fn row(&self, r: usize) -> &[f64] {
        &self.rows[r * self.dim..(r + 1) * self.dim]
    }
    /// The information `sum X_i^T X_i` of `members`.
    pub fn information(&self, members: &[usize]) -> DMatrix<f64> {
        let p = self.dim;
        let mut m = DMatrix::zeros(p, p);
        for &i in members {
            for r in self.starts[i]..self.starts[i + 1] {
                let x = self.row(r);
                for a in 0..p {
                    for b in 0..p {
                        m[(a, b)] += x[a] * x[b];
                    }
                }
            }
        }
        m
    }
}

/// Settings of [`select`].
#[derive(Clone, Debug, PartialEq)]
pub struct ExchangeOptions {
    /// Readings to choose.
    pub n: usize,
    pub criterion: Criterion,
    /// At most this many distinct groups (bar mountings) in the design. Default `None`.
    pub max_groups: Option<usize>,
    /// Seeded random starts after the greedy one. Default 2.
    pub restarts: usize,
    pub seed: u64,
    /// Most exchanges per start. Default 2000.
    pub max_exchanges: usize,
    /// Ridge added to `M` (scaled units, where a reading adds about 1 to each diagonal entry).
    /// Default 1e-4.
    pub ridge: f64,
}

impl Default for ExchangeOptions {
    fn default() -> Self {
        ExchangeOptions {
            n: 0,
            criterion: Criterion::D,
            max_groups: None,
            restarts: 2,
            seed: 1,
            max_exchanges: 2000,
            ridge: 1e-4,
        }
    }
}

/// Why a selection cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExchangeError {
    #[error("asked for {asked} readings from {available} candidates")]
    TooMany { asked: usize, available: usize },
    #[error("asked for no readings")]
    Zero,
    #[error("criterion I needs a weight matrix of size {0}")]
    NoWeight(usize),
    #[error("max_groups must be at least 1")]
    NoGroups,
    #[error("the options are invalid: {0}")]
    Invalid(&'static str),
}

/// A chosen design.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Selection {
    /// Candidate indices, ascending.
    pub selected: Vec<usize>,
    pub criterion: Criterion,
    /// The criterion of the design without the ridge: `log det M` (D), `tr M^-1` (A),
    /// `lambda_min(M)` (E), `tr(W M^-1)` (I); infinite (A, I) or `-inf` (D) for a singular design.
    pub value: f64,
    /// Exchanges made in the start that won.
    pub exchanges: usize,
    /// Which start won: 0 the greedy one, k the k-th random one.
    pub start: usize,
    /// Distinct groups in the design.
    pub groups: usize,
}

/// The selector's state for one design.
struct State<'a> {
    c: &'a CandidateRows,
    criterion: Criterion,
    weight: Option<&'a DMatrix<f64>>,
    /// Largest rows per candidate; blocks are stored `kmax^2` apart.
    kmax: usize,
    m: DMatrix<f64>,
    minv: DMatrix<f64>,
    /// `D_i` blocks (k_i x k_i, stride kmax^2).
    d: Vec<f64>,
    /// `A_i` blocks (A and I only).
    a: Vec<f64>,
    member: Vec<bool>,
    group_count: Vec<usize>,
    ridge: f64,
}

impl<'a> State<'a> {
    fn new(
        c: &'a CandidateRows,
        criterion: Criterion,
        weight: Option<&'a DMatrix<f64>>,
        ridge: f64,
    ) -> State<'a> {
        let kmax = (0..c.len()).map(|i| c.n_rows(i)).max().unwrap_or(1).max(1);
        let n_groups = c.groups.iter().max().map_or(1, |g| g + 1);
        let mut s = State {
            c,
            criterion,
            weight,
            kmax,
            m: DMatrix::identity(c.dim, c.dim) * ridge,
            minv: DMatrix::zeros(c.dim, c.dim),
            d: vec![0.0; c.len() * kmax * kmax],
            a: vec![0.0; c.len() * kmax * kmax],
            member: vec![false; c.len()],
            group_count: vec![0; n_groups],
            ridge,
        };
        s.refresh();
        s
    }

    fn tracks_a(&self) -> bool {
        matches!(self.criterion, Criterion::A | Criterion::I)
    }

    /// `W v` (the identity for A).
    fn weigh(&self, v: &DVector<f64>) -> DVector<f64> {
        match self.weight {
            Some(w) if self.criterion == Criterion::I => w * v,
            _ => v.clone(),
        }
    }

    /// Recomputes `M^-1`, `D_i` and `A_i` from `M` (after many updates, against drift).
    fn refresh(&mut self) {
        let p = self.c.dim;
        self.minv = match self.m.clone().cholesky() {
            Some(ch) => ch.inverse(),
            None => self
                .m
                .clone()
                .pseudo_inverse(1e-300)
                .unwrap_or_else(|_| DMatrix::zeros(p, p)),
        };
        let b = if self.tracks_a() {
            let w = match self.weight {
                Some(w) if self.criterion == Criterion::I => w.clone(),
                _ => DMatrix::identity(p, p),
            };
            Some(&self.minv * w * &self.minv)
        } else {
            None
        };
        let kk = self.kmax * self.kmax;
        let mut u = DVector::zeros(p);
        let mut ub = vec![DVector::zeros(p); self.kmax];
        let mut um = vec![DVector::zeros(p); self.kmax];
        for i in 0..self.c.len() {
            let s = self.c.starts[i];
            let k = self.c.n_rows(i);
            for r in 0..k {
                u.copy_from_slice(self.c.row(s + r));
                um[r] = &self.minv * &u;
                if let Some(b) = &b {
                    ub[r] = b * &u;
                }
            }
            for r in 0..k {
                let xr = self.c.row(s + r);
                for t in 0..k {
                    self.d[i * kk + r * k + t] = dot(xr, um[t].as_slice());
                    if b.is_some() {
                        self.a[i * kk + r * k + t] = dot(xr, ub[t].as_slice());
                    }
                }
            }
        }
    }

    /// Adds (`sign = 1`) or removes (`-1`) one row `x` of the design.
    fn update_row(&mut self, x: &[f64], sign: f64) {
        let p = self.c.dim;
        let xv = DVector::from_column_slice(x);
        let v = &self.minv * &xv;
        let dk = dot(x, v.as_slice());
        let c = sign / (1.0 + sign * dk);
        let (z, vwv) = if self.tracks_a() {
            let wv = self.weigh(&v);
            (Some(&self.minv * &wv), dot(v.as_slice(), wv.as_slice()))
        } else {
            (None, 0.0)
        };
        let kk = self.kmax * self.kmax;
        let mut s = [0.0; 8];
        let mut y = [0.0; 8];
        for i in 0..self.c.len() {
            let st = self.c.starts[i];
            let k = self.c.n_rows(i);
            for r in 0..k {
                let xr = self.c.row(st + r);
                s[r] = dot(xr, v.as_slice());
                if let Some(z) = &z {
                    y[r] = dot(xr, z.as_slice());
                }
            }
            let base = i * kk;
            for r in 0..k {
                for t in 0..k {
                    self.d[base + r * k + t] -= c * s[r] * s[t];
                    if z.is_some() {
                        self.a[base + r * k + t] +=
                            -c * (s[r] * y[t] + y[r] * s[t]) + c * c * vwv * s[r] * s[t];
                    }
                }
            }
        }
        for a in 0..p {
            for b in 0..p {
                self.minv[(a, b)] -= c * v[a] * v[b];
                self.m[(a, b)] += sign * x[a] * x[b];
            }
        }
    }

    fn apply(&mut self, i: usize, sign: f64) {
        for r in self.c.starts[i]..self.c.starts[i + 1] {
            let x = self.c.row(r).to_vec();
            self.update_row(&x, sign);
        }
        self.member[i] = sign > 0.0;
        let g = self.c.groups[i];
        if sign > 0.0 {
            self.group_count[g] += 1;
        } else {
            self.group_count[g] -= 1;
        }
    }

    /// Change in the loss (the criterion to minimise) of adding (`sign = 1`) or removing
    /// (`-1`) candidate `i`, from the maintained blocks; `None` if the change is not finite.
    fn delta(&self, i: usize, sign: f64) -> Option<f64> {
        let k = self.c.n_rows(i);
        let kk = self.kmax * self.kmax;
        if k == 1 {
            // One row: the 1 x 1 blocks in closed form.
            let g = 1.0 + sign * self.d[i * kk];
            if g.is_nan() || g <= 0.0 {
                return None;
            }
            return Some(match self.criterion {
                Criterion::D | Criterion::E => -g.ln(),
                Criterion::A | Criterion::I => -sign * self.a[i * kk] / g,
            });
        }
        let mut blk = [0.0; 64];
        for t in 0..k * k {
            blk[t] = sign * self.d[i * kk + t];
        }
        for r in 0..k {
            blk[r * k + r] += 1.0;
        }
        let logdet = small_cholesky(&mut blk[..k * k], k)?;
        match self.criterion {
            // Loss -log det M: adding changes it by -log det(I + D), removing by -log det(I - D).
            Criterion::D | Criterion::E => Some(-logdet),
            Criterion::A | Criterion::I => {
                let tr = small_trace_solve(&blk[..k * k], &self.a[i * kk..i * kk + k * k], k);
                Some(-sign * tr)
            }
        }
    }

    /// The smallest eigenvalue of `M + sign X_i^T X_i`, exactly.
    fn lambda_min_with(&self, i: usize, sign: f64) -> f64 {
        let mut m = self.m.clone();
        for r in self.c.starts[i]..self.c.starts[i + 1] {
            let x = self.c.row(r);
            for a in 0..self.c.dim {
                for b in 0..self.c.dim {
                    m[(a, b)] += sign * x[a] * x[b];
                }
            }
        }
        lambda_min(&m)
    }

    fn eligible_to_add(&self, i: usize, max_groups: Option<usize>) -> bool {
        if self.member[i] {
            return false;
        }
        match max_groups {
            Some(cap) if self.group_count[self.c.groups[i]] == 0 => {
                self.group_count.iter().filter(|&&n| n > 0).count() < cap
            }
            _ => true,
        }
    }

    /// The candidate to add (best loss change) among the eligible ones.
    fn best_add(&self, max_groups: Option<usize>) -> Option<usize> {
        self.best_adds(max_groups, 1).first().copied()
    }

    /// Up to `k` candidates to add, best loss change first (ties: lowest index first). E ranks
    /// by its exact smallest eigenvalue among the first-order best few.
    fn best_adds(&self, max_groups: Option<usize>, k: usize) -> Vec<usize> {
        if self.criterion == Criterion::E {
            return self.best_e(true, max_groups, None).into_iter().collect();
        }
        let mut best: Vec<(usize, f64)> = Vec::with_capacity(k + 1);
        for i in 0..self.c.len() {
            if !self.eligible_to_add(i, max_groups) {
                continue;
            }
            let Some(d) = self.delta(i, 1.0) else {
                continue;
            };
            if best.len() < k || d < best[best.len() - 1].1 {
                let at = best.partition_point(|&(_, b)| b <= d);
                best.insert(at, (i, d));
                best.truncate(k);
            }
        }
        best.into_iter().map(|b| b.0).collect()
    }

    /// The member other than `except` whose removal costs least.
    fn best_remove_except(&self, except: usize) -> Option<usize> {
        if self.criterion == Criterion::E {
            return self.best_e(false, None, Some(except));
        }
        let mut best: Option<(usize, f64)> = None;
        for i in (0..self.c.len()).filter(|&i| self.member[i] && i != except) {
            let d = self.delta(i, -1.0).unwrap_or(f64::INFINITY);
            if best.is_none_or(|(_, b)| d < b) {
                best = Some((i, d));
            }
        }
        best.map(|b| b.0)
    }

    /// E: rank candidates by the first-order change of the smallest eigenvalue
    /// (`|X_i u_min|^2`), then evaluate the best few exactly.
    fn best_e(
        &self,
        adding: bool,
        max_groups: Option<usize>,
        except: Option<usize>,
    ) -> Option<usize> {
        const EXACT: usize = 8;
        let eig = self.m.clone().symmetric_eigen();
        let kmin = (0..self.c.dim)
            .min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]))
            .unwrap_or(0);
        let u = eig.eigenvectors.column(kmin);
        let mut scored: Vec<(usize, f64)> = (0..self.c.len())
            .filter(|&i| Some(i) != except)
            .filter(|&i| {
                if adding {
                    self.eligible_to_add(i, max_groups)
                } else {
                    self.member[i]
                }
            })
            .map(|i| {
                let g: f64 = (self.c.starts[i]..self.c.starts[i + 1])
                    .map(|r| dot(self.c.row(r), u.as_slice()).powi(2))
                    .sum();
                (i, g)
            })
            .collect();
        // Adding: largest first-order gain first; removing: smallest first-order loss first.
        if adding {
            scored.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        } else {
            scored.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        }
        let sign = if adding { 1.0 } else { -1.0 };
        scored
            .iter()
            .take(EXACT)
            .map(|&(i, _)| (i, self.lambda_min_with(i, sign)))
            .fold(None, |best: Option<(usize, f64)>, (i, l)| match best {
                Some((_, b)) if b >= l => best,
                _ => Some((i, l)),
            })
            .map(|b| b.0)
    }

    fn members(&self) -> Vec<usize> {
        (0..self.c.len()).filter(|&i| self.member[i]).collect()
    }

    /// Non-members (whatever their group) by the loss change of adding them, best first (ties:
    /// lowest index), at most `k`.
    fn add_order(&self, k: usize) -> Vec<usize> {
        let mut scored: Vec<(usize, f64)> = (0..self.c.len())
            .filter(|&i| !self.member[i])
            .filter_map(|i| self.delta(i, 1.0).map(|d| (i, d)))
            .collect();
        let order = |a: &(usize, f64), b: &(usize, f64)| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0));
        if k < scored.len() {
            scored.select_nth_unstable_by(k, order);
            scored.truncate(k);
        }
        scored.sort_by(order);
        scored.into_iter().map(|s| s.0).collect()
    }

    /// The swap (add `j` from `adds`, remove member `i`) of least exact loss change, by the
    /// rank-`(k_j + k_i)` update `M' = M + U C U^T`, `U = [X_j^T X_i^T]`, `C = diag(I, -I)`:
    /// with `S = C + U^T M^-1 U` and `H = U^T B U` (`B = M^-1 W M^-1`), the loss changes by
    /// `-tr(S^-1 H)` (A, I) or `-log(det C det S)` (D). Only the cross blocks
    /// `X_j M^-1 X_i^T`, `X_j B X_i^T` are new; the rest are the maintained blocks. Swaps that
    /// would use more than `max_groups` groups are skipped. `(j, i, change)`; ties: the first.
    fn best_swap(&self, adds: &[usize], max_groups: Option<usize>) -> Option<(usize, usize, f64)> {
        let p = self.c.dim;
        let kk = self.kmax * self.kmax;
        let members = self.members();
        let b = self.tracks_a().then(|| {
            let w = match self.weight {
                Some(w) if self.criterion == Criterion::I => w * &self.minv,
                _ => self.minv.clone(),
            };
            &self.minv * w
        });
        // The cross blocks of every (add, member) pair at once, as two matrix products:
        // rows `add_first[a]..` are add `a`'s, columns `first[m]..` member `m`'s.
        let stack = |list: &[usize]| {
            let mut first = Vec::with_capacity(list.len() + 1);
            let mut n = 0;
            for &i in list {
                first.push(n);
                n += self.c.n_rows(i);
            }
            first.push(n);
            let mut x = DMatrix::zeros(n, p);
            for (&i, &f) in list.iter().zip(&first) {
                for r in 0..self.c.n_rows(i) {
                    for (t, v) in self.c.row(self.c.starts[i] + r).iter().enumerate() {
                        x[(f + r, t)] = *v;
                    }
                }
            }
            (x, first)
        };
        let (xa, add_first) = stack(adds);
        let (xm, first) = stack(&members);
        let xmt = xm.transpose();
        let dcm = &xa * (&self.minv * &xmt);
        let acm = b.as_ref().map(|b| &xa * (b * &xmt));
        let used = self.group_count.iter().filter(|&&n| n > 0).count();
        let mut best: Option<(usize, usize, f64)> = None;
        let mut sm = [0.0; SWAP_MAX * SWAP_MAX];
        let mut hm = [0.0; SWAP_MAX * SWAP_MAX];
        for (aj, &j) in adds.iter().enumerate() {
            let kj = self.c.n_rows(j);
            let gj = self.c.groups[j];
            let fj = add_first[aj];
            for (mi, &i) in members.iter().enumerate() {
                let gi = self.c.groups[i];
                if let Some(cap) = max_groups {
                    let freed = usize::from(self.group_count[gi] == 1 && gi != gj);
                    let opened = usize::from(self.group_count[gj] == 0);
                    if used - freed + opened > cap {
                        continue;
                    }
                }
                let ki = self.c.n_rows(i);
                let fi = first[mi];
                if kj == 1 && ki == 1 {
                    // The 2 x 2 system in closed form (ball-bar readings: one row each).
                    let dji = dcm[(fj, fi)];
                    let (dj, di) = (self.d[j * kk], self.d[i * kk]);
                    // det(C) det(S) = det(M') / det(M), positive for a nonsingular swap.
                    let ratio = (1.0 + dj) * (1.0 - di) + dji * dji;
                    // NaN fails too.
                    if ratio.is_nan() || ratio <= 0.0 {
                        continue;
                    }
                    let change = match &acm {
                        Some(acm) => {
                            let aji = acm[(fj, fi)];
                            let (aj, ai) = (self.a[j * kk], self.a[i * kk]);
                            ((1.0 + dj) * ai - (1.0 - di) * aj - 2.0 * dji * aji) / ratio
                        }
                        None => -ratio.ln(),
                    };
                    if change.is_finite() && best.is_none_or(|(_, _, c)| change < c) {
                        best = Some((j, i, change));
                    }
                    continue;
                }
                let n = kj + ki;
                for r in 0..n {
                    for t in 0..n {
                        let (d, a) = match (r < kj, t < kj) {
                            (true, true) => {
                                (self.d[j * kk + r * kj + t], self.a[j * kk + r * kj + t])
                            }
                            (false, false) => {
                                let (r, t) = (r - kj, t - kj);
                                (self.d[i * kk + r * ki + t], self.a[i * kk + r * ki + t])
                            }
                            (true, false) => (
                                dcm[(fj + r, fi + t - kj)],
                                acm.as_ref().map_or(0.0, |m| m[(fj + r, fi + t - kj)]),
                            ),
                            (false, true) => (
                                dcm[(fj + t, fi + r - kj)],
                                acm.as_ref().map_or(0.0, |m| m[(fj + t, fi + r - kj)]),
                            ),
                        };
                        sm[r * n + t] = d;
                        hm[r * n + t] = a;
                    }
                    sm[r * n + r] += if r < kj { 1.0 } else { -1.0 };
                }
                let Some((tr, det)) = small_lu_trace(&mut sm[..n * n], &hm[..n * n], n) else {
                    continue;
                };
                let det_c_s = if ki.is_multiple_of(2) { det } else { -det };
                let change = match self.criterion {
                    Criterion::A | Criterion::I => -tr,
                    _ if det_c_s > 0.0 => -det_c_s.ln(),
                    _ => continue,
                };
                if best.is_none_or(|(_, _, c)| change < c) {
                    best = Some((j, i, change));
                }
            }
        }
        best
    }

    /// The loss of the current design with the ridge (what the steps compare).
    fn loss(&self) -> f64 {
        criterion_loss(&self.m, self.criterion, self.weight)
    }
}

fn lambda_min(m: &DMatrix<f64>) -> f64 {
    m.clone()
        .symmetric_eigenvalues()
        .iter()
        .fold(f64::INFINITY, |a, &v| a.min(v))
}

/// The loss (criterion to minimise) of information `m`: `-log det`, `tr m^-1`, `-lambda_min`,
/// `tr(W m^-1)`; `+inf` for a singular `m`.
fn criterion_loss(m: &DMatrix<f64>, criterion: Criterion, weight: Option<&DMatrix<f64>>) -> f64 {
    match criterion {
        Criterion::E => -lambda_min(m),
        _ => {
            let Some(ch) = m.clone().cholesky() else {
                return f64::INFINITY;
            };
            match criterion {
                Criterion::D => -2.0 * ch.l().diagonal().iter().map(|v| v.ln()).sum::<f64>(),
                Criterion::A => ch.inverse().trace(),
                _ => {
                    let w = weight.expect("checked by select");
                    (w * ch.inverse()).trace()
                }
            }
        }
    }
}

/// The criterion value ([`Selection::value`]) of `members`, without a ridge.
pub fn criterion_value(
    c: &CandidateRows,
    members: &[usize],
    criterion: Criterion,
    weight: Option<&DMatrix<f64>>,
) -> f64 {
    let loss = criterion_loss(&c.information(members), criterion, weight);
    match criterion {
        Criterion::D | Criterion::E => -loss,
        _ => loss,
    }
}

/// Candidates tried to add, best first, before an exchange gives up: the best add alone often
/// pairs with no improving removal when a slightly worse one does.
const ADD_TRIES: usize = 8;

/// Exchanges until no exchange improves the loss; returns the number made. Each exchange tries
/// the [`ADD_TRIES`] best candidates to add in turn, each with the member whose removal then
/// costs least, and makes the first that improves the loss.
fn exchange(state: &mut State, opts: &ExchangeOptions) -> usize {
    let mut made = 0;
    let mut loss = state.loss();
    while made < opts.max_exchanges {
        let mut improved = false;
        for add in state.best_adds(opts.max_groups, ADD_TRIES) {
            state.apply(add, 1.0);
            let remove = state.best_remove_except(add);
            if let Some(remove) = remove {
                state.apply(remove, -1.0);
                let new_loss = state.loss();
                if new_loss < loss - 1e-10 * loss.abs().max(1.0) {
                    loss = new_loss;
                    improved = true;
                    break;
                }
                state.apply(remove, 1.0);
            }
            state.apply(add, -1.0);
        }
        if !improved {
            break;
        }
        made += 1;
        if made % 64 == 0 {
            state.refresh();
        }
    }
    state.refresh();
    made
}

/// Fedorov-type exchanges: the best swap of the [`SWAP_ADDS`] best candidates to add against
/// every member, by its exact loss change ([`State::best_swap`]), until none improves the loss.
/// Returns the number made.
fn exchange_pairs(state: &mut State, max_exchanges: usize, max_groups: Option<usize>) -> usize {
    let mut made = 0;
    let mut loss = state.loss();
    while made < max_exchanges {
        let adds = state.add_order(SWAP_ADDS);
        let Some((j, i, change)) = state.best_swap(&adds, max_groups) else {
            break;
        };
        let tol = 1e-10 * loss.abs().max(1.0);
        if change.is_nan() || change >= -tol {
            break;
        }
        state.apply(j, 1.0);
        state.apply(i, -1.0);
        let new_loss = state.loss();
        // The exact loss guards against the maintained blocks' drift.
        if new_loss.is_nan() || new_loss >= loss - tol {
            state.apply(i, 1.0);
            state.apply(j, -1.0);
            break;
        }
        loss = new_loss;
        made += 1;
        if made % 64 == 0 {
            state.refresh();
        }
    }
    state.refresh();
    made
}

/// Candidates to add that a Fedorov exchange pairs with every member.
const SWAP_ADDS: usize = 256;

/// Exchanges a start to convergence: DETMAX-style exchanges (cheap steps), then the
/// Fedorov-type ones from where they stop (D, A, I; E has no exact swap change).
fn exchange_start(state: &mut State, opts: &ExchangeOptions) -> usize {
    let made = exchange(state, opts);
    if state.criterion == Criterion::E {
        return made;
    }
    made + exchange_pairs(
        state,
        opts.max_exchanges.saturating_sub(made),
        opts.max_groups,
    )
}

/// Chooses `opts.n` of the candidates by the criterion (see the module docs). `weight` is the
/// `P x P` matrix of criterion I (ignored by the others).
pub fn select(
    c: &CandidateRows,
    weight: Option<&DMatrix<f64>>,
    opts: &ExchangeOptions,
) -> Result<Selection, ExchangeError> {
    Ok(select_starts(c, weight, opts)?.swap_remove(0))
}

/// Every start's design, each exchanged to convergence, best first (least loss; ties: the
/// earlier start): the greedy start and the `opts.restarts` random ones
/// ([`Selection::start`] says which).
pub fn select_starts(
    c: &CandidateRows,
    weight: Option<&DMatrix<f64>>,
    opts: &ExchangeOptions,
) -> Result<Vec<Selection>, ExchangeError> {
    let mut starts: Vec<(usize, Vec<usize>, usize, f64)> = exchanged_starts(c, weight, opts)?
        .into_iter()
        .enumerate()
        .map(|(k, (members, made, loss))| (k, members, made, loss))
        .collect();
    starts.sort_by(|a, b| a.3.total_cmp(&b.3).then(a.0.cmp(&b.0)));
    Ok(starts
        .into_iter()
        .map(|(start, selected, exchanges, _)| {
            let mut groups: Vec<usize> = selected.iter().map(|&i| c.groups[i]).collect();
            groups.sort_unstable();
            groups.dedup();
            Selection {
                value: criterion_value(c, &selected, opts.criterion, weight),
                selected,
                criterion: opts.criterion,
                exchanges,
                start,
                groups: groups.len(),
            }
        })
        .collect())
}

/// Each start's members, exchanges made and loss (with the ridge), in start order.
fn exchanged_starts(
    c: &CandidateRows,
    weight: Option<&DMatrix<f64>>,
    opts: &ExchangeOptions,
) -> Result<Vec<(Vec<usize>, usize, f64)>, ExchangeError> {
    if opts.n == 0 {
        return Err(ExchangeError::Zero);
    }
    if opts.n > c.len() {
        return Err(ExchangeError::TooMany {
            asked: opts.n,
            available: c.len(),
        });
    }
    if opts.max_groups == Some(0) {
        return Err(ExchangeError::NoGroups);
    }
    let consistent = c.starts.len() == c.len() + 1
        && c.starts.first() == Some(&0)
        && c.starts.windows(2).all(|w| w[0] <= w[1])
        && c.starts[c.len()] * c.dim == c.rows.len();
    if !consistent {
        return Err(ExchangeError::Invalid(
            "the candidates' row ranges do not match their rows",
        ));
    }
    if (0..c.len()).any(|i| c.n_rows(i) > SWAP_MAX / 2) {
        return Err(ExchangeError::Invalid("a candidate has more than 8 rows"));
    }
    if !(opts.ridge > 0.0 && opts.ridge.is_finite()) {
        return Err(ExchangeError::Invalid("ridge must be positive"));
    }
    if opts.criterion == Criterion::I
        && weight.is_none_or(|w| w.nrows() != c.dim || w.ncols() != c.dim)
    {
        return Err(ExchangeError::NoWeight(c.dim));
    }
    // The greedy start (D-greedy for E).
    let start_criterion = if opts.criterion == Criterion::E {
        Criterion::D
    } else {
        opts.criterion
    };
    let mut state = State::new(c, start_criterion, weight, opts.ridge);
    for _ in 0..opts.n {
        let Some(i) = state.best_add(opts.max_groups) else {
            break;
        };
        state.apply(i, 1.0);
    }
    state.criterion = opts.criterion;
    state.refresh();
    let made = exchange_start(&mut state, opts);
    let mut starts = vec![(state.members(), made, state.loss())];
    let mut rng = rng_from_seed(opts.seed);
    for _ in 1..=opts.restarts {
        let mut s = State::new(c, opts.criterion, weight, opts.ridge);
        let mut tries = 0;
        while s.members().len() < opts.n && tries < 100 * c.len() {
            let i = rng.random_range(0..c.len());
            if s.eligible_to_add(i, opts.max_groups) {
                s.member[i] = true;
                s.group_count[c.groups[i]] += 1;
            }
            tries += 1;
        }
        s.m = c.information(&s.members()) + DMatrix::identity(c.dim, c.dim) * s.ridge;
        s.refresh();
        let made = exchange_start(&mut s, opts);
        starts.push((s.members(), made, s.loss()));
    }
    Ok(starts)
}

#[cfg(test)]
mod tests;
