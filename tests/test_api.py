"""The public API: names from SPEC.md exist and every function runs under jit(vmap)."""

import jax
import jax.numpy as jnp
import numpy as np

import hrijax
from hrijax import control, geometry, gmm, intent, kalman, soft_dtw

SPEC_NAMES = {
    geometry: [
        "fixed_xyz_angles",
        "relative_rotation",
        "to_frame",
        "from_frame",
        "fit_homogeneous",
        "mirror",
        "arm_joint_angles",
    ],
    soft_dtw: [
        "dtw",
        "dtw_distance",
        "soft_dtw",
        "soft_dtw_divergence",
        "pairwise_dtw",
        "select_template",
        "warp_to",
        "weighted_average",
        "generalize",
        "dba",
        "soft_dtw_barycenter",
        "pchip_fill",
        "remove_segments",
        "generalize_interpolated",
        "generalize_mdtw",
        "moving_average",
    ],
    gmm: ["fit_gmm", "gmr", "bic", "select_n_components", "time_normalize"],
    kalman: [
        "constant_acceleration_model",
        "kf_init",
        "kf_step",
        "kf_filter",
        "likelihood",
        "confidence",
    ],
    control: ["guided_q_learning", "mix_actions"],
    intent: ["fit_line", "predict_bowl", "enumerate_plans", "prune_plans", "imperative_actions"],
}


def test_spec_names_exported():
    for module, names in SPEC_NAMES.items():
        for name in names:
            assert name in module.__all__ and callable(getattr(module, name)), name
    assert hrijax.__version__


def test_series_functions_under_jit_vmap(rng):
    xs = jnp.asarray(rng.normal(size=(3, 4, 20, 2)).astype(np.float32))  # sets x demos
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    cases = {
        "pchip_fill": lambda s, k: soft_dtw.pchip_fill(soft_dtw.remove_segments(k, s[0], 3, 0.3)),
        "moving_average": lambda s, k: soft_dtw.moving_average(s[0], 5),
        "weighted_average": lambda s, k: soft_dtw.weighted_average(s),
        "select_template": lambda s, k: soft_dtw.select_template(s),
        "pairwise_dtw": lambda s, k: soft_dtw.pairwise_dtw(s),
        "dba": lambda s, k: soft_dtw.dba(s, n_iter=2).barycenter,
        "soft_dtw_divergence": lambda s, k: soft_dtw.soft_dtw_divergence(s[0], s[1], 0.3),
        "warp_to": lambda s, k: soft_dtw.warp_to(s[0], s[1], soft_dtw.dtw(s[0], s[1]).path),
        "time_normalize": lambda s, k: soft_dtw.time_normalize(s[0], 50),
        "fit_homogeneous": lambda s, k: geometry.fit_homogeneous(
            s[0, :, :2] @ jnp.ones((2, 3)) + jnp.arange(60.0).reshape(20, 3) ** 1.5,
            s[1, :, :2] @ jnp.ones((2, 3)),
        ),
        "mirror": lambda s, k: geometry.mirror(jnp.concatenate([s[0], s[1, :, :1]], 1)),
    }
    for name, f in cases.items():
        out = jax.jit(jax.vmap(f))(xs, keys)
        assert out.shape[0] == 3, name
