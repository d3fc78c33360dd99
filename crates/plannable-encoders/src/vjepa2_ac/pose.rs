//! The robot-state conventions of V-JEPA 2-AC (DROID post-training), on
//! tensors: a state is `[x, y, z, roll, pitch, yaw, gripper]` with the
//! angles scipy's extrinsic `"xyz"` Euler angles in radians (the rotation
//! `R = Rz(yaw) Ry(pitch) Rx(roll)`); an action is `[Δxyz, euler_xyz(R_Δ),
//! Δgripper]` with `R_{t+1} = R_Δ R_t`.
//!
//! Ported from facebookresearch/vjepa2 `notebooks/utils/mpc_utils.py`
//! (`compute_new_pose`) and `app/vjepa_droid/droid.py` (`poses_to_diffs`),
//! which go through `scipy.spatial.transform.Rotation`; here the Euler
//! conversions are written out in float64 (`atan2` forms), which agree with
//! scipy away from gimbal lock (`|pitch| = π/2`, where the angles are not
//! unique and scipy picks yaw 0 with a warning).

use tch::{Kind, Tensor};

/// Rotation matrices `[..., 3, 3]` of extrinsic `"xyz"` Euler angles `[..., 3]`
/// (`Rotation.from_euler("xyz", angles).as_matrix()`), in the input's dtype.
pub fn euler_xyz_to_matrix(angles: &Tensor) -> Tensor {
    let a = |i: i64| angles.select(-1, i);
    let (x, y, z) = (a(0), a(1), a(2));
    let (cx, sx, cy, sy, cz, sz) = (x.cos(), x.sin(), y.cos(), y.sin(), z.cos(), z.sin());
    let rows = [
        &cy * &cz,
        &sx * &sy * &cz - &cx * &sz,
        &cx * &sy * &cz + &sx * &sz,
        &cy * &sz,
        &sx * &sy * &sz + &cx * &cz,
        &cx * &sy * &sz - &sx * &cz,
        -&sy,
        &sx * &cy,
        &cx * &cy,
    ];
    let mut shape = angles.size();
    shape.pop();
    shape.extend([3, 3]);
    Tensor::stack(&rows, -1).reshape(shape)
}

/// Extrinsic `"xyz"` Euler angles `[..., 3]` of rotation matrices `[..., 3, 3]`
/// (`Rotation.from_matrix(m).as_euler("xyz")`): roll and yaw in `(-π, π]`,
/// pitch in `[-π/2, π/2]`.
pub fn matrix_to_euler_xyz(m: &Tensor) -> Tensor {
    let r = |i: i64, j: i64| m.select(-2, i).select(-1, j);
    let roll = r(2, 1).atan2(&r(2, 2));
    let pitch = (-r(2, 0)).atan2(&(r(0, 0).square() + r(1, 0).square()).sqrt());
    let yaw = r(1, 0).atan2(&r(0, 0));
    Tensor::stack(&[roll, pitch, yaw], -1)
}

/// `mpc_utils.compute_new_pose`: the states `[..., 7]` after the actions
/// `[..., 7]`: `xyz + Δxyz`, `R ← R_Δ · R`, gripper `clip(g + Δg, 0, 1)`.
/// Computed in float64, returned in the pose's dtype.
pub fn compute_new_pose(pose: &Tensor, action: &Tensor) -> Tensor {
    let kind = pose.kind();
    let (p, a) = (pose.to_kind(Kind::Double), action.to_kind(Kind::Double));
    let xyz = p.narrow(-1, 0, 3) + a.narrow(-1, 0, 3);
    let r =
        euler_xyz_to_matrix(&a.narrow(-1, 3, 3)).matmul(&euler_xyz_to_matrix(&p.narrow(-1, 3, 3)));
    let grip = (p.narrow(-1, 6, 1) + a.narrow(-1, 6, 1)).clamp(0.0, 1.0);
    Tensor::cat(&[xyz, matrix_to_euler_xyz(&r), grip], -1).to_kind(kind)
}

/// `droid.py::poses_to_diffs`: the actions `[..., T-1, 7]` between
/// consecutive states `[..., T, 7]`: `p_{t+1} - p_t`,
/// `euler_xyz(R_{t+1} R_tᵀ)`, `g_{t+1} - g_t`. Computed in float64,
/// returned in the states' dtype; `T = 1` gives no actions.
pub fn actions_from_states(states: &Tensor) -> Tensor {
    let kind = states.kind();
    let s = states.to_kind(Kind::Double);
    let t = s.size()[s.dim() - 2];
    if t < 2 {
        let mut shape = s.size();
        let n = shape.len();
        shape[n - 2] = 0;
        return Tensor::zeros(shape, (kind, s.device()));
    }
    let (from, to) = (s.narrow(-2, 0, t - 1), s.narrow(-2, 1, t - 1));
    let rotation = euler_xyz_to_matrix(&to.narrow(-1, 3, 3))
        .matmul(&euler_xyz_to_matrix(&from.narrow(-1, 3, 3)).transpose(-2, -1));
    Tensor::cat(
        &[
            to.narrow(-1, 0, 3) - from.narrow(-1, 0, 3),
            matrix_to_euler_xyz(&rotation),
            to.narrow(-1, 6, 1) - from.narrow(-1, 6, 1),
        ],
        -1,
    )
    .to_kind(kind)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(v: &[f64], shape: &[i64]) -> Tensor {
        Tensor::from_slice(v).view(shape)
    }

    fn max_abs(a: &Tensor, b: &Tensor) -> f64 {
        (a - b).abs().max().double_value(&[])
    }

    #[test]
    fn single_axis_angles_give_the_textbook_rotations() {
        let (s, c) = (0.3f64.sin(), 0.3f64.cos());
        let rz = euler_xyz_to_matrix(&t(&[0.0, 0.0, 0.3], &[3]));
        let want = t(&[c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0], &[3, 3]);
        assert!(max_abs(&rz, &want) < 1e-12);
        let rx = euler_xyz_to_matrix(&t(&[0.3, 0.0, 0.0], &[3]));
        let want = t(&[1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c], &[3, 3]);
        assert!(max_abs(&rx, &want) < 1e-12);
    }

    #[test]
    fn extrinsic_xyz_is_z_after_y_after_x_and_round_trips() {
        let angles = t(&[0.4, -0.7, 2.5, -2.9, 1.1, -0.2], &[2, 3]);
        let m = euler_xyz_to_matrix(&angles);
        let axis = |i: usize, v: f64| {
            let mut a = [0.0; 3];
            a[i] = v;
            euler_xyz_to_matrix(&t(&a, &[3]))
        };
        let composed = axis(2, 2.5).matmul(&axis(1, -0.7)).matmul(&axis(0, 0.4));
        assert!(max_abs(&m.get(0), &composed) < 1e-12);
        assert!(max_abs(&matrix_to_euler_xyz(&m), &angles) < 1e-12);
    }

    #[test]
    fn actions_from_states_invert_compute_new_pose() {
        let states = t(
            &[
                0.1, 0.2, 0.3, 0.5, -0.4, 1.0, 0.2, //
                0.15, 0.1, 0.35, 0.7, -0.2, 1.3, 0.9, //
                0.0, 0.0, 0.0, -2.0, 0.3, -3.0, 0.0,
            ],
            &[3, 7],
        );
        let actions = actions_from_states(&states);
        assert_eq!(actions.size(), [2, 7]);
        let next = compute_new_pose(&states.narrow(0, 0, 2), &actions);
        assert!(max_abs(&next, &states.narrow(0, 1, 2)) < 1e-12);
        assert_eq!(actions_from_states(&states.narrow(0, 0, 1)).size(), [0, 7]);
    }

    #[test]
    fn the_gripper_is_clipped_to_0_1() {
        let pose = t(
            &[
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2,
            ],
            &[2, 7],
        );
        let action = t(
            &[
                0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.5,
            ],
            &[2, 7],
        );
        let g = compute_new_pose(&pose, &action).select(-1, 6);
        assert_eq!(Vec::<f64>::try_from(g).unwrap(), [1.0, 0.0]);
    }
}
