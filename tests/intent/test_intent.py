"""Bowl prediction (line fit) and plan inference against numpy / brute force."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hrijax import intent as I

BOWLS = np.array([[0.45, -0.35, 0.05], [0.55, 0.0, 0.05], [0.45, 0.35, 0.05]])


def test_fit_line_matches_numpy_svd(x64, rng):
    for _ in range(5):
        p = rng.normal(size=(3, 3)) + np.arange(3)[:, None] * rng.normal(size=3)
        c, d = I.fit_line(p)
        _, _, vt = np.linalg.svd(p - p.mean(0))
        ref = vt[0] * np.sign(vt[0] @ (p[-1] - p[0]))
        np.testing.assert_allclose(c, p.mean(0), atol=1e-12)
        np.testing.assert_allclose(d, ref, atol=1e-10)
    # perpendicular distance by the cross product
    c, d = np.zeros(3), np.array([1.0, 0.0, 0.0])
    perp, along = I.line_distances(jnp.asarray(c), jnp.asarray(d), BOWLS)
    np.testing.assert_allclose(perp, np.linalg.norm(np.cross(BOWLS, d), axis=1), atol=1e-12)
    np.testing.assert_allclose(along, BOWLS[:, 0], atol=1e-12)


def test_predict_bowl_conditions():
    start = np.array([0.0, 0.0, 0.05])
    toward = lambda b, s: start + s[:, None] * (BOWLS[b] - start)  # noqa: E731
    pts = toward(1, np.array([0.2, 0.3, 0.4]))
    assert int(I.predict_bowl(pts, BOWLS, 0.05)) == 1
    assert int(I.predict_bowl(pts[::-1], BOWLS, 0.05)) == -1  # moving away: bowl behind
    still = np.tile(start, (3, 1)) + 1e-4 * np.arange(3)[:, None]
    assert int(I.predict_bowl(still, BOWLS, 0.05)) == -1  # no significant motion
    assert int(I.predict_bowl(pts, BOWLS, 0.6)) == -1  # two bowls within: single-bowl rule
    with pytest.raises(ValueError, match="d_thresh"):
        I.predict_bowl(pts, BOWLS, 0.0)
    with pytest.raises(ValueError, match="points"):
        I.predict_bowl(np.zeros((3, 2)), BOWLS, 0.1)


def test_distance_in_the_table_plane_by_default():
    """A hand that releases 100 mm above the bowl: its line passes about 90 mm from
    the bowl in 3-D, so a 50 mm threshold never fires there; in the table plane the
    line runs through the bowl."""
    bowls = np.array([[0.4, 0.0, 0.05], [0.0, 0.4, 0.05]])
    start, release = np.array([0.0, 0.0, 0.05]), bowls[0] + [0.0, 0.0, 0.10]
    pts = start + np.array([0.3, 0.4, 0.5])[:, None] * (release - start)
    assert int(I.predict_bowl(pts, bowls, 0.05)) == 0
    assert int(I.predict_bowl(pts, bowls, 0.05, dims=(0, 1, 2))) == -1
    path = start + np.linspace(0, 1, 20)[:, None] * (release - start)
    assert int(I.first_prediction(path, bowls, 0.05).bowl) == 0
    assert int(I.first_prediction(path, bowls, 0.05, dims=(0, 1, 2)).bowl) == -1
    with pytest.raises(ValueError, match="dims must be"):
        I.predict_bowl(pts, bowls, 0.05, dims=(1, 2))


def test_first_prediction_and_thresholds_vmap():
    s = np.linspace(0, 1, 40)
    path = np.array([0.0, 0.0, 0.05]) + s[:, None] * (BOWLS[2] - np.array([0.0, 0.0, 0.05]))
    path[:10] = path[0]  # holding at the pick
    fp = I.first_prediction(path, BOWLS, 0.05, start=10)
    assert int(fp.bowl) == 2 and int(fp.step) >= 12
    many = I.first_prediction(path, BOWLS, jnp.array([0.01, 0.05, 0.1]), start=10)
    assert many.step.shape == (3,)
    assert int(I.first_prediction(path, BOWLS, 0.05, start=10, stop=5).step) == -1
    f = jax.jit(jax.vmap(lambda p, t: I.first_prediction(p, BOWLS, t, start=10)))
    out = f(jnp.stack([path, path]), jnp.array([0.05, 0.1]))
    assert out.bowl.tolist() == [2, 2]


def brute_force(order, n_bowls, menu, ingredients, contents, robot):
    plans = []
    for bowls in itertools.permutations(range(n_bowls), len(order)):
        plan = {b: set(menu[d]) for d, b in zip(order, bowls, strict=True)}
        ok = all(
            ingredients[i] in plan.get(b, set())
            for b in range(n_bowls)
            for i in range(len(ingredients))
            if contents[b, i]
        )
        if ok:
            plans.append(plan)
    acts = np.zeros_like(contents)
    for b in range(n_bowls):
        for i, name in enumerate(ingredients):
            if (
                robot[i]
                and not contents[b, i]
                and plans
                and all(name in p.get(b, set()) for p in plans)
            ):
                acts[b, i] = True
    return len(plans), acts


def test_plans_against_brute_force(rng):
    menu = I.MENU
    for _ in range(25):
        n_bowls = int(rng.integers(2, 5))
        n_dishes = int(rng.integers(1, n_bowls + 1))
        order = list(rng.choice(sorted(menu), n_dishes))
        ps = I.enumerate_plans(order, n_bowls)
        contents = rng.random((n_bowls, len(ps.ingredients))) < 0.2
        robot = rng.random(len(ps.ingredients)) < 0.5
        valid = I.prune_plans(ps.plans, contents)
        acts = I.imperative_actions(ps.plans, valid, contents, robot)
        n_ref, acts_ref = brute_force(order, n_bowls, menu, ps.ingredients, contents, robot)
        assert int(np.sum(valid)) == n_ref
        np.testing.assert_array_equal(np.asarray(acts), acts_ref)


def test_thesis_worked_example():
    # rice predicted for B2: only fried rice has rice, so B2 is FR and needs the eggs
    ps = I.enumerate_plans(["FR", "FN"], 3)
    contents = I.contents_array({1: ["rice"]}, 3, ps.ingredients)
    valid = I.prune_plans(ps.plans, contents)
    assert all(a[0] == 1 for a in ps.assignment[np.asarray(valid)])
    robot = np.array([i == "eggs" for i in ps.ingredients])
    acts = np.asarray(I.imperative_actions(ps.plans, valid, contents, robot))
    assert np.argwhere(acts).tolist() == [[1, ps.ingredients.index("eggs")]]


def test_plan_errors():
    with pytest.raises(ValueError, match="at least one dish"):
        I.enumerate_plans([], 3)
    with pytest.raises(ValueError, match="unknown dish"):
        I.enumerate_plans(["FR", "pizza"], 3)
    with pytest.raises(ValueError, match="cannot be served"):
        I.enumerate_plans(["FR", "FN", "SP"], 2)
    with pytest.raises(ValueError, match="unknown ingredient"):
        I.contents_array({0: ["tofu"]}, 3, ("rice", "veg", "eggs", "noodles"))
    with pytest.raises(ValueError, match="unknown ingredient"):
        I.enumerate_plans(["FR"], 3, ingredients=("rice", "veg"))


def test_bayesian_posterior_points_at_the_goal():
    s = np.linspace(0, 1, 30) ** 2
    start = np.array([0.0, 0.0, 0.05])
    path = start + s[:, None] * (BOWLS[0] - start)
    post = np.asarray(I.bowl_posterior(path, BOWLS, beta=50.0))
    np.testing.assert_allclose(post.sum(1), 1.0, rtol=1e-6)
    assert np.argmax(post[-1]) == 0 and post[-1, 0] > post[5, 0]
    step, bowl = I.first_confident(post, 0.9)
    assert int(bowl) == 0 and 0 < int(step) < 30
    with pytest.raises(ValueError, match="beta"):
        I.bowl_posterior(path, BOWLS, beta=-1.0)


def test_progress_posterior():
    s = np.linspace(0, 1, 30) ** 2
    start = np.array([0.0, 0.0, 0.05])
    path = start + s[:, None] * (BOWLS[2] - start)
    post = np.asarray(I.bowl_posterior(path, BOWLS, beta=50.0, model="progress", start=3))
    np.testing.assert_allclose(post[:4], 1 / 3, rtol=1e-6)  # nothing learnt until the pick
    assert np.argmax(post[-1]) == 2
    with pytest.raises(ValueError, match="model"):
        I.bowl_posterior(path, BOWLS, model="oracle")


def _session_reference(plans, contents, valid, ing, pb, b, robot):
    """The session update written out in numpy (as the thesis' Figs. 5.4/5.5 walk it)."""
    ok = lambda c, v: np.all(~c[None] | plans, axis=(1, 2)) & v  # noqa: E731
    if pb >= 0:
        guess = contents.copy()
        guess[pb, ing] = True
        pred_valid = ok(guess, valid)
    else:
        pred_valid = valid
    contents = contents.copy()
    contents[b, ing] = True
    new_valid = ok(contents, valid)
    basis = pred_valid if (pb >= 0 and pred_valid.any()) else new_valid
    every = np.all(plans | ~basis[:, None, None], axis=0) & basis.any()
    acts = every & ~contents & robot[None]
    return contents | acts, new_valid, pred_valid, acts


def test_session_step_against_reference(rng):
    plans = I.enumerate_plans(["FR", "SP"], 3)
    P = plans.plans
    robot = np.array([i == "eggs" for i in plans.ingredients])
    step = jax.jit(lambda st, i, pb, b: I.session_step(P, st, i, pb, b, robot))
    for _trial in range(10):
        state = I.session_start(P)
        contents, valid = np.zeros(P.shape[1:], bool), np.ones(P.shape[0], bool)
        for _ in range(4):
            ing = int(rng.integers(P.shape[2]))
            b = int(rng.integers(3))
            pb = int(rng.choice([-1, b, (b + 1) % 3]))  # none, right or wrong prediction
            state, rep = step(state, ing, pb, b)
            contents, valid, pred_valid, acts = _session_reference(
                P, contents, valid, ing, pb, b, robot
            )
            np.testing.assert_array_equal(state.contents, contents)
            np.testing.assert_array_equal(state.valid, valid)
            np.testing.assert_array_equal(rep.predicted_valid, pred_valid)
            np.testing.assert_array_equal(rep.actions, acts)


def test_session_worked_example():
    """Rice predicted for B2 -> the robot puts the eggs into B2 before the rice lands."""
    plans = I.enumerate_plans(["FR", "SP"], 3)
    ing = list(plans.ingredients)
    robot = np.array([i == "eggs" for i in ing])
    state = I.session_start(plans.plans)
    state, rep = I.session_step(plans.plans, state, ing.index("rice"), 1, 1, robot)
    assert bool(rep.actions[1, ing.index("eggs")]) and int(np.sum(rep.actions)) == 1
    assert bool(state.contents[1, ing.index("eggs")])
