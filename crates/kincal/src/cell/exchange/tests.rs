use super::*;
use crate::random::standard_normal;

fn random_rows(n: usize, p: usize, k: usize, seed: u64) -> CandidateRows {
    let mut rng = rng_from_seed(seed);
    let rows = (0..n * k * p).map(|_| standard_normal(&mut rng)).collect();
    CandidateRows {
        dim: p,
        rows,
        starts: (0..=n).map(|i| i * k).collect(),
        groups: (0..n).map(|i| i % 3).collect(),
    }
}

/// The maintained blocks equal a direct computation after a run of updates.
#[test]
fn rank_one_updates_match_a_direct_computation() {
    for k in [1, 3] {
        let c = random_rows(40, 5, k, 7);
        let w = DMatrix::from_fn(5, 5, |i, j| if i == j { 2.0 + i as f64 } else { 0.1 });
        let mut s = State::new(&c, Criterion::I, Some(&w), 1e-3);
        for i in [3, 9, 1, 20, 33, 7, 12] {
            s.apply(i, 1.0);
        }
        s.apply(9, -1.0);
        let (d, a) = (s.d.clone(), s.a.clone());
        let m = c.information(&[3, 1, 20, 33, 7, 12]) + DMatrix::identity(5, 5) * 1e-3;
        assert!((&s.m - &m).norm() < 1e-9);
        s.refresh();
        let scale = d.iter().chain(&a).fold(0.0f64, |m, v| m.max(v.abs()));
        for (x, y) in d.iter().chain(&a).zip(s.d.iter().chain(&s.a)) {
            // Updates from a ridge of 1e-3 lose about 1e-8 (drift the selector refreshes away).
            assert!((x - y).abs() < 1e-6 * scale, "{x} vs {y}");
        }
    }
}

fn weight(p: usize) -> DMatrix<f64> {
    DMatrix::from_fn(p, p, |i, j| if i == j { 2.0 + i as f64 } else { 0.1 })
}

/// A state with `members` in it, by the direct information (as a random start is made).
fn state_with<'a>(
    c: &'a CandidateRows,
    criterion: Criterion,
    w: &'a DMatrix<f64>,
    members: &[usize],
) -> State<'a> {
    let mut s = State::new(c, criterion, Some(w), 1e-3);
    for &i in members {
        s.member[i] = true;
        s.group_count[c.groups[i]] += 1;
    }
    s.m = c.information(members) + DMatrix::identity(c.dim, c.dim) * 1e-3;
    s.refresh();
    s
}

/// The loss of `members` (with the ridge) straight from its definition, by nalgebra's
/// inverse and determinant.
fn direct_loss(
    c: &CandidateRows,
    members: &[usize],
    criterion: Criterion,
    w: &DMatrix<f64>,
    ridge: f64,
) -> f64 {
    let p = c.dim;
    let mut m = DMatrix::identity(p, p) * ridge;
    for &i in members {
        for r in c.starts[i]..c.starts[i + 1] {
            let x = DVector::from_column_slice(&c.rows[r * p..(r + 1) * p]);
            m += &x * x.transpose();
        }
    }
    match criterion {
        Criterion::D => -m.determinant().ln(),
        Criterion::A => m.try_inverse().unwrap().trace(),
        _ => (w * m.try_inverse().unwrap()).trace(),
    }
}

/// Every swap's change from `best_swap` (one add at a time, so its best member is the
/// scan's answer) against the direct losses of every swap: the best member and its change.
#[test]
fn swap_changes_match_a_direct_computation() {
    for (k, criterion) in [
        (1, Criterion::I),
        (1, Criterion::A),
        (1, Criterion::D),
        (3, Criterion::I),
        (3, Criterion::D),
    ] {
        let c = random_rows(30, 5, k, 11);
        let w = weight(5);
        let members = [0, 4, 7, 9, 13, 18, 22, 27];
        let s = state_with(&c, criterion, &w, &members);
        let before = direct_loss(&c, &members, criterion, &w, 1e-3);
        for j in (0..30).filter(|j| !members.contains(j)) {
            let (jj, i, change) = s.best_swap(&[j], None).unwrap();
            assert_eq!(jj, j);
            let direct = |out: usize| {
                let mut m: Vec<usize> = members.iter().copied().filter(|&x| x != out).collect();
                m.push(j);
                direct_loss(&c, &m, criterion, &w, 1e-3) - before
            };
            let (best_i, best) = members
                .iter()
                .map(|&out| (out, direct(out)))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            let tol = 1e-7 * before.abs().max(1.0);
            assert!(
                (change - direct(i)).abs() < tol,
                "{criterion:?} k={k}: {change} vs {}",
                direct(i)
            );
            assert!(
                i == best_i || (direct(i) - best).abs() < tol,
                "{criterion:?}: {i} vs {best_i}"
            );
        }
    }
}

/// The Fedorov-type exchanges never end worse than where they start, and from a random
/// start on a larger pool they end no worse than the DETMAX-style ones alone.
#[test]
fn pair_exchanges_never_end_worse_than_their_start() {
    let c = random_rows(200, 8, 1, 5);
    let w = weight(8);
    let opts = ExchangeOptions {
        n: 20,
        criterion: Criterion::I,
        ..ExchangeOptions::default()
    };
    for start in 0..4u64 {
        let mut rng = rng_from_seed(start);
        let mut members: Vec<usize> = Vec::new();
        while members.len() < 20 {
            let i = rng.random_range(0..200);
            if !members.contains(&i) {
                members.push(i);
            }
        }
        let mut s = state_with(&c, Criterion::I, &w, &members);
        let before = s.loss();
        exchange_pairs(&mut s, 2000, None);
        assert!(s.loss() <= before);
        let mut detmax = state_with(&c, Criterion::I, &w, &members);
        exchange(&mut detmax, &opts);
        let after_detmax = detmax.loss();
        exchange_start(&mut detmax, &opts);
        assert!(
            detmax.loss() <= after_detmax,
            "{} > {after_detmax}",
            detmax.loss()
        );
        assert_eq!(s.members().len(), 20);
    }
}

/// Inconsistent row ranges and oversized candidates are errors, not panics.
#[test]
fn malformed_candidates_are_errors() {
    let mut c = random_rows(10, 3, 1, 1);
    c.starts.pop();
    let opts = ExchangeOptions {
        n: 4,
        ..ExchangeOptions::default()
    };
    assert!(matches!(
        select(&c, None, &opts),
        Err(ExchangeError::Invalid(_))
    ));
    let big = random_rows(3, 2, 9, 1);
    let two = ExchangeOptions { n: 2, ..opts };
    assert!(matches!(
        select(&big, None, &two),
        Err(ExchangeError::Invalid(_))
    ));
}
