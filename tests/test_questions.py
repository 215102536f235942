"""Yes/no questions to the operator (§11.2): exact gains against plain loops, the noisy-answer
update against brute-force Bayes, the short form, and the village's mud question."""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine import priors
from rabrl_jax.engine.question_ranking import candidate_questions
from rabrl_jax.engine.questions import parse_answer

NAMES = ("grass", "asphalt", "mud")


@pytest.fixture(scope="module")
def post():
    """A posterior with a random log-prior over W = {-1, 0, 1, 2}^3 (64 vectors, some 0)."""
    space = rj.RewardSpace([-1.0, 0.0, 1.0, 2.0], 3)
    rng = np.random.default_rng(5)
    lp = rng.normal(0.0, 2.0, space.size)
    lp[rng.random(space.size) < 0.2] = -np.inf
    return rj.Posterior.from_prior(space, beta=0.5, step_cost=4.0, prior=lp)


def h2(p):
    return 0.0 if p <= 0 or p >= 1 else -(p * math.log2(p) + (1 - p) * math.log2(1 - p))


def truth_loop(q, w):
    rhs = w[q.other] if q.other is not None else q.threshold
    return {">=": w[q.feature] >= rhs, ">": w[q.feature] > rhs,
            "<=": w[q.feature] <= rhs, "<": w[q.feature] < rhs}[q.op]  # fmt: skip


def norm_entropy(m):
    return -sum(x * math.log2(x) for x in m if x > 0) / math.log2(len(m))


def marg_entropies(p, space):
    out = []
    for d in range(space.num_features):
        m = [sum(p[n] for n in range(space.size) if space.weights[n, d] == v) for v in space.values]
        out.append(norm_entropy(m))
    return np.array(out)


@pytest.mark.parametrize("noise", [0.05, 0.3])
def test_gain_equals_plain_loop(post, noise):
    """gain = H(A) - E_w H(A | w) (all features), H(A) - E_f H(A | w_F = f) (F = {mud}), and
    the entropy drops, each a plain loop over the weight vectors."""
    space, p = post.space, post.prob
    ranked = rj.suggest_questions(post, noise=noise, names=NAMES)
    on_mud = {q.short: q for q in rj.suggest_questions(post, noise=noise, names=NAMES,
                                                       features="mud")}  # fmt: skip
    assert len(ranked) == len(candidate_questions(space.values, NAMES)) == 6 + 9
    assert all(a.gain >= b.gain for a, b in zip(ranked, ranked[1:], strict=False))
    for q in ranked:
        t = [truth_loop(q, w) for w in space.weights]
        p_yes = sum(p[n] * ((1 - noise) if t[n] else noise) for n in range(space.size))
        want = h2(p_yes) - sum(p[n] * h2((1 - noise) if t[n] else noise) for n in range(space.size))
        assert q.gain == pytest.approx(want, abs=1e-12)
        assert q.p_yes == pytest.approx(p_yes, abs=1e-12)
        # features = {mud}: group the weight vectors by their mud value
        h_cond = 0.0
        for v in space.values:
            idx = [n for n in range(space.size) if space.weights[n, 2] == v]
            pf = sum(p[n] for n in idx)
            if pf > 0:
                py = sum(p[n] * ((1 - noise) if t[n] else noise) for n in idx) / pf
                h_cond += pf * h2(py)
        assert on_mud[q.short].gain == pytest.approx(h2(p_yes) - h_cond, abs=1e-12)
        # entropy drop: the two answers' posteriors, by Bayes' rule in a loop
        h_after = np.zeros(3)
        for yes in (True, False):
            like = [(1 - noise) if t[n] == yes else noise for n in range(space.size)]
            joint = [p[n] * like[n] for n in range(space.size)]
            pa = sum(joint)
            h_after += pa * marg_entropies([j / pa for j in joint], space)
        np.testing.assert_allclose(q.entropy_drop, marg_entropies(p, space) - h_after, atol=1e-12)


@pytest.mark.parametrize("short,yes,noise", [("mud<grass", True, 0.05), ("asphalt>=1", False, 0.2),
                                             ("grass<=0.5", True, 0.49)])  # fmt: skip
def test_answer_equals_brute_force_bayes(post, short, yes, noise):
    q = rj.parse_question(short, NAMES)
    out = post.answer(q, yes, noise=noise)
    p = post.prob
    joint = np.array([
        p[n] * ((1 - noise) if truth_loop(q, w) == yes else noise)
        for n, w in enumerate(post.space.weights)
    ])  # fmt: skip
    np.testing.assert_allclose(out.prob, joint / joint.sum(), atol=1e-14)
    np.testing.assert_allclose(np.exp(out.log_prior), joint / joint.sum(), atol=1e-14)  # no demos
    again = post.answer(short, yes, noise=noise, names=NAMES)  # the short form
    np.testing.assert_array_equal(again.log_prob, out.log_prob)


def test_answer_is_kept_by_update_and_equals_a_refit(post):
    """An answer folds into the prior: answer -> update equals a fit of all demonstrations with
    the answered prior (the 6 x 6 map of test_posterior_update)."""
    phi, pas, rng = ref.random_map(0, 6, 6, 2)
    demos = [ref.random_walk_demo(pas, rng, 5) for _ in range(2)]
    mdp = rj.GridMDP(phi, pas, dtype=jnp.float64)
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 2)
    kw = dict(beta=0.6, prior=priors.modified_uniform())
    fit = rj.discrete_posterior(mdp, demos[:1], space, keep_values=True, **kw)
    ans = fit.answer("w0>=w1", False, noise=0.1)
    up = ans.update(mdp, demos[1:])
    full = rj.discrete_posterior(mdp, demos, space, beta=0.6, prior=ans.log_prior)
    np.testing.assert_allclose(up.log_prob, full.log_prob, atol=1e-9)
    np.testing.assert_array_equal(up.log_likelihood, full.log_likelihood)


def test_answer_on_several_betas(post):
    """Each beta's posterior is conditioned; questions are ranked for one beta only."""
    lp = np.stack([post.log_prob, np.log(np.full(post.space.size, 1 / post.space.size))])
    multi = dataclasses.replace(post, beta=np.array([0.3, 0.6]), log_prob=lp)
    ans = multi.answer("mud>=asphalt", True, noise=0.1, names=NAMES)
    w = post.space.weights
    like = np.where(w[:, 2] >= w[:, 1], 0.9, 0.1)
    for b in range(2):
        joint = multi.prob[b] * like
        np.testing.assert_allclose(ans.prob[b], joint / joint.sum(), atol=1e-12)
    with pytest.raises(ValueError, match="several betas"):
        rj.suggest_questions(multi)


def test_short_form_and_text():
    q = rj.parse_question("gravel>=grass", ("grass", "gravel"))
    assert (q.feature, q.op, q.other, q.threshold) == (1, ">=", 0, None)
    assert q.text == "is gravel at least as good as grass?"
    assert q.short == str(q) == "gravel>=grass"
    t = rj.parse_question(" mud < -0.5 ", NAMES)
    assert (t.feature, t.op, t.threshold) == (2, "<", -0.5)
    assert t.short == "mud<-0.5" and t.text == "is mud worth less than -0.5 on the reward scale?"
    assert rj.parse_question("mud<grass", NAMES).text == "is mud worse than grass?"
    for q in candidate_questions([-2.0, -1.0, 0.0, 1.0], NAMES):
        assert rj.parse_question(q.short, NAMES) == q
    assert parse_answer("grass>gravel:yes", ("grass", "gravel"))[1] is True
    assert parse_answer("grass > gravel : No", ("grass", "gravel"))[1] is False
    assert rj.Question(0, ">=", other=1).short == "w0>=w1"


@pytest.mark.parametrize(
    "text,match",
    [
        ("sand>=grass", "unknown feature 'sand'"),
        ("grass>=sand", "unknown feature 'sand'"),
        ("grass=>mud", "cannot read the question"),
        ("grass", "cannot read the question"),
        ("grass>=grass", "with itself"),
        ("grass>=inf", "finite"),
    ],
)
def test_parse_errors(text, match):
    with pytest.raises(ValueError, match=match):
        rj.parse_question(text, NAMES)


@pytest.mark.parametrize(
    "answer,match", [("mud<grass", "QUESTION:yes"), ("mud<grass:maybe", "yes or no")]
)
def test_parse_answer_errors(answer, match):
    with pytest.raises(ValueError, match=match):
        parse_answer(answer, NAMES)


@pytest.mark.parametrize("noise", [0.0, 0.5, -0.1, 0.7, "x", None])
def test_noise_outside_the_open_interval(post, noise):
    with pytest.raises(ValueError, match=r"noise must be"):
        post.answer("w0>=w1", True, noise=noise)
    with pytest.raises(ValueError, match=r"noise must be"):
        rj.suggest_questions(post, noise=noise)


def test_argument_errors(post):
    with pytest.raises(ValueError, match="True or False"):
        post.answer("w0>=w1", "yes")
    with pytest.raises(ValueError, match="not about these 3 features"):
        post.answer(rj.Question(3, ">=", threshold=0.0), True)
    with pytest.raises(ValueError, match="unknown feature 'sand'"):
        rj.suggest_questions(post, names=NAMES, features=["sand"])
    with pytest.raises(ValueError, match="2 feature names given for 3"):
        rj.suggest_questions(post, names=NAMES[:2])
    with pytest.raises(TypeError, match="Posterior"):
        rj.suggest_questions(dataclasses.asdict(rj.Question(0, ">=", threshold=0.0)))


@pytest.fixture(
    scope="module",
    params=[True, pytest.param(False, marks=pytest.mark.slow)],  # the full village: ~15 s
    ids=["small village", "full village"],
)
def village_posterior(request):
    from rabrl_jax.experiments import village as vexp
    from rabrl_jax.scenarios import village

    scen = village.generate(0, small=request.param).scenario
    space = rj.RewardSpace(vexp.VALUES, scen.mdp.num_features)
    post = rj.discrete_posterior(
        scen.mdp, list(scen.demos), space, beta=vexp.BETA, prior=priors.modified_uniform()
    )
    return scen, post, vexp.EPSILON


def test_village_top_question_is_about_mud(village_posterior):
    """The village's demonstrations never cross mud: the top question concerns mud; after
    "mud is worse than grass: yes" mud's entropy drops and its risk-averse weight stays the
    lowest; "grass is at least as good as mud: yes" drops it much more."""
    scen, post, eps = village_posterior
    names = tuple(scen.terrains)
    mud = names.index("mud")
    top = rj.suggest_questions(post, names=names)[0]
    assert mud in (top.feature, top.other), top.short
    h0 = post.entropy()[mud]
    after = post.answer(rj.parse_question("mud<grass", names), True)
    w = after.risk_averse_weights(eps)
    assert after.entropy()[mud] < h0
    assert np.argmin(w) == mud and w[mud] < np.delete(w, mud).min()
    tie = post.answer("grass>=mud", True, names=names)
    assert tie.entropy()[mud] < h0 - 0.2


def test_feature_names_given_as_one_string_are_refused():
    # names="abc" was read as the three names a, b, c (names="grass" as five letters)
    mdp = rj.GridMDP(np.eye(3)[np.array([[0, 1, 2], [2, 1, 0]])])
    space = rj.RewardSpace([-1.0, 0.0, 1.0], 3)
    post = rj.discrete_posterior(mdp, [rj.Demonstration([(0, 0), (0, 1), (0, 2)])], space, beta=0.5)
    with pytest.raises(ValueError, match="a list of 3 names, got the string 'abc'"):
        rj.suggest_questions(post, names="abc")
    with pytest.raises(ValueError, match="a list of 3 names, got the string 'abc'"):
        post.answer("a<b", True, names="abc")
    assert rj.suggest_questions(post, names=["a", "b", "c"], questions=["a<b"])[0].short == "a<b"
