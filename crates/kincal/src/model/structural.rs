//! How many parameters end-point data can identify, for any chain (mimic joints included).

use crate::model::Model;

/// Relative singular-value threshold of [`max_identifiable`]: `solve::rank`'s default, so that
/// the count and the identifiability analysis agree on what is determined.
const STRUCTURAL_RANK_TOLERANCE: f64 = 1e-9;

/// The most parameters end-point poses can identify: equation 1 ([`Model::max_identifiable`])
/// for independent joints; for a chain with mimic joints, the rank of
/// the pose Jacobian (columns scaled to unit norm) over seeded random readings inside the
/// limits. Equation 1's `5 n_r + 3 n_p + 6` assumes independent joints; a mimic joint moving
/// with its master (a telescoping column's collinear stages, a levelling joint parallel to the
/// boom) makes parameters enter only in combinations the equation cannot count.
pub fn max_identifiable(model: &Model) -> usize {
    if !model.has_mimic() {
        return model.max_identifiable();
    }
    use crate::model::kinematics::{
        Chain, Workspace, forward_kinematics, orientation_param_jacobian, point_param_jacobian,
    };
    use rand::{RngExt, SeedableRng};
    let chain = Chain::new(model);
    let mut ws = Workspace::new(&chain);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let np = model.n_params();
    let configs = np / 3 + 8;
    let mut jac = nalgebra::DMatrix::<f64>::zeros(6 * configs, np);
    let mut rows = vec![vec![0.0; np]; 6];
    for c in 0..configs {
        let q: Vec<f64> = model
            .reading_joints()
            .map(|j| {
                let (lo, hi) = j.finite_limits();
                if hi > lo {
                    rng.random_range(lo..=hi)
                } else {
                    lo
                }
            })
            .collect();
        let pose = forward_kinematics(&chain, &mut ws, &q);
        let [r0, r1, r2, r3, r4, r5] = rows.get_disjoint_mut([0, 1, 2, 3, 4, 5]).expect("six rows");
        point_param_jacobian(&chain, &ws, &pose.translation_mm, [r0, r1, r2]);
        orientation_param_jacobian(&chain, &ws, [r3, r4, r5]);
        for (k, row) in rows.iter().enumerate() {
            for (i, &v) in row.iter().enumerate() {
                jac[(6 * c + k, i)] = v;
            }
        }
    }
    for mut col in jac.column_iter_mut() {
        let norm = col.norm();
        if norm > 0.0 {
            col /= norm;
        }
    }
    let sv = jac.singular_values();
    let top = sv.max();
    sv.iter()
        .filter(|&&s| s > STRUCTURAL_RANK_TOLERANCE * top)
        .count()
}
