"""Yes/no questions to the operator about the reward weights, and their noisy answers (§11.2).

A question is a comparison whose truth is a function of the weight vector ``w``:

- two features: ``w_i >= w_j`` ("is gravel at least as good as grass?"), or ``>``, ``<=``,
  ``<``;
- a feature and a threshold ``t`` on the reward scale: ``w_i >= t`` ("is mud worth at least
  0?"), or ``>``, ``<=``, ``<``.

The operator's answer ``A`` is modelled with an error rate ``epsilon`` (``noise``):

.. math:: P(A = \\text{yes} | w) = 1 - \\epsilon \\text{ if } q(w) \\text{ else } \\epsilon,

so answering conditions the posterior (and is kept as part of the prior, so that later
demonstrations add to it: :meth:`rabrl_jax.Posterior.answer`):

.. math:: \\log P(w | D, A) = \\log P(w | D) + \\log P(A | w) - \\log P(A | D).

The short form (``"mud<grass"``, ``"mud>=0"``) is what :func:`parse_question` reads and
:attr:`Question.short` writes.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np

__all__ = [
    "OPERATORS",
    "Question",
    "answer_log_likelihood",
    "check_noise",
    "feature_names",
    "parse_answer",
    "parse_question",
]

OPERATORS = (">=", ">", "<=", "<")
"""The comparisons a question may make, in the order the parser tries them."""

_PAIR_TEXT = {
    ">=": "is {a} at least as good as {b}?",
    ">": "is {a} better than {b}?",
    "<=": "is {a} at most as good as {b}?",
    "<": "is {a} worse than {b}?",
}
_THRESHOLD_TEXT = {
    ">=": "is {a} worth at least {t} on the reward scale?",
    ">": "is {a} worth more than {t} on the reward scale?",
    "<=": "is {a} worth at most {t} on the reward scale?",
    "<": "is {a} worth less than {t} on the reward scale?",
}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_QUESTION = re.compile(r"^\s*([^<>=\s]+)\s*(>=|<=|>|<)\s*([^<>=\s]+)\s*$")


def feature_names(num_features: int, names=None) -> tuple[str, ...]:
    """``names`` as a tuple of ``D`` distinct names, or ``w0 .. w{D-1}`` for ``None``.

    Raises:
      ValueError: on a wrong count, repeated names, or a name that is not a word
        (letters, digits, ``_``, ``-``, not starting with a digit).
    """
    D = int(num_features)
    if names is None:
        return tuple(f"w{i}" for i in range(D))
    if isinstance(names, str):  # "abc" was read as the names a, b, c
        raise ValueError(f"feature names must be a list of {D} names, got the string {names!r}")
    out = tuple(str(n) for n in names)
    if len(out) != D:
        raise ValueError(f"{len(out)} feature names given for {D} features")
    if len(set(out)) != D:
        raise ValueError(f"feature names must be distinct, got {list(out)}")
    for n in out:
        if not _NAME.match(n):
            raise ValueError(f"feature name {n!r} must be a word (letters, digits, _ or -)")
    return out


@dataclasses.dataclass(frozen=True)
class Question:
    """A yes/no question about the weights: ``w[feature] op w[other]`` or
    ``w[feature] op threshold`` (exactly one of ``other`` and ``threshold`` is set).

    Attributes:
      feature: index of the feature asked about.
      op: one of :data:`OPERATORS`.
      other: index of the feature it is compared with, or ``None``.
      threshold: the reward-scale value it is compared with, or ``None``.
      names: the ``D`` feature names used in :attr:`text` and :attr:`short`.
      gain: expected information gain of the answer, in bits, when ranked
        (:func:`rabrl_jax.suggest_questions`); ``nan`` otherwise.
      p_yes: probability of the answer "yes" under the posterior and the noise model.
      p_true: posterior probability that the comparison holds.
      entropy_drop: ``D`` expected drops of each feature's normalised marginal entropy (3.14)
        over the two answers, when ranked.
    """

    feature: int
    op: str
    other: int | None = None
    threshold: float | None = None
    names: tuple[str, ...] = ()
    gain: float = math.nan
    p_yes: float = math.nan
    p_true: float = math.nan
    entropy_drop: tuple[float, ...] = ()

    def __post_init__(self):
        if self.op not in OPERATORS:
            raise ValueError(f"op must be one of {OPERATORS}, got {self.op!r}")
        if (self.other is None) == (self.threshold is None):
            raise ValueError("a question compares with exactly one of other and threshold")
        D = len(self.names)
        for k in (self.feature, self.other):
            if k is not None and (int(k) < 0 or (D and int(k) >= D)):
                raise ValueError(f"feature index {k} out of range for {D} features")
        if self.other is not None and self.other == self.feature:
            raise ValueError("a question compares two different features")
        if self.threshold is not None and not math.isfinite(self.threshold):
            raise ValueError(f"threshold must be finite, got {self.threshold!r}")

    def _name(self, k: int) -> str:
        return self.names[k] if self.names else f"w{k}"

    @property
    def short(self) -> str:
        """The parseable short form, e.g. ``"gravel>=grass"``, ``"mud<0"``."""
        rhs = self._name(self.other) if self.other is not None else f"{self.threshold:g}"
        return f"{self._name(self.feature)}{self.op}{rhs}"

    @property
    def text(self) -> str:
        """The question in words, e.g. ``"is gravel at least as good as grass?"``."""
        a = self._name(self.feature)
        if self.other is not None:
            return _PAIR_TEXT[self.op].format(a=a, b=self._name(self.other))
        return _THRESHOLD_TEXT[self.op].format(a=a, t=f"{self.threshold:g}")

    def __str__(self) -> str:
        return self.short

    def holds(self, weights) -> np.ndarray:
        """``[N]`` bool: whether the comparison holds for each weight vector ``[N, D]``."""
        w = np.asarray(weights, np.float64)
        lhs = w[..., self.feature]
        rhs = w[..., self.other] if self.other is not None else float(self.threshold)
        return {
            ">=": np.greater_equal,
            ">": np.greater,
            "<=": np.less_equal,
            "<": np.less,
        }[self.op](lhs, rhs)

    def with_names(self, names) -> Question:
        """The same question with feature names ``names``."""
        return dataclasses.replace(self, names=feature_names(len(names), names))


def check_noise(noise) -> float:
    """``noise`` as a float in ``(0, 0.5)``.

    Raises:
      ValueError: otherwise (0 would make a wrong answer impossible, 0.5 an answer
        uninformative).
    """
    try:
        e = float(noise)
    except (TypeError, ValueError):
        raise ValueError(f"noise must be a number in (0, 0.5), got {noise!r}") from None
    if not 0.0 < e < 0.5:
        raise ValueError(
            f"noise must be in (0, 0.5) (the probability that an answer is wrong), got {noise!r}"
        )
    return e


def answer_log_likelihood(question: Question, yes: bool, weights, noise: float) -> np.ndarray:
    """``[N]`` ``log P(A | w)``: ``log(1 - noise)`` where the answer matches ``q(w)``,
    ``log(noise)`` elsewhere."""
    e = check_noise(noise)
    match = question.holds(weights) == bool(yes)
    return np.where(match, math.log1p(-e), math.log(e))


def parse_question(text: str, names) -> Question:
    """A :class:`Question` from its short form: ``NAME OP NAME`` or ``NAME OP NUMBER`` with
    ``OP`` one of ``>= > <= <`` (spaces allowed), e.g. ``"grass>gravel"``, ``"mud >= 0"``.

    Raises:
      ValueError: on bad syntax, an unknown feature name, or the same feature on both sides.
    """
    names = tuple(names)
    m = _QUESTION.match(str(text))
    if not m:
        raise ValueError(
            f"cannot read the question {text!r}: write NAME OP NAME or NAME OP NUMBER with OP "
            f"one of >=, >, <=, < (e.g. 'grass>=mud', 'mud<0')"
        )
    a, op, b = m.groups()
    if a not in names:
        raise ValueError(f"unknown feature {a!r} in {text!r}; the features are {list(names)}")
    if b in names:
        if b == a:
            raise ValueError(f"{text!r} compares {a!r} with itself")
        return Question(names.index(a), op, other=names.index(b), names=names)
    try:
        t = float(b)
    except ValueError:
        raise ValueError(
            f"unknown feature {b!r} in {text!r}; the features are {list(names)} (or a number)"
        ) from None
    if not math.isfinite(t):
        raise ValueError(f"the threshold in {text!r} must be finite")
    return Question(names.index(a), op, threshold=t, names=names)


_YES = {"yes": True, "y": True, "true": True, "1": True}
_NO = {"no": False, "n": False, "false": False, "0": False}


def parse_answer(text: str, names) -> tuple[Question, bool]:
    """``(question, yes)`` from ``"QUESTION:ANSWER"``, e.g. ``"grass>gravel:yes"``
    (answers ``yes``/``no``, ``y``/``n``, ``true``/``false``).

    Raises:
      ValueError: on a missing or unknown answer, or as :func:`parse_question`.
    """
    q, sep, ans = str(text).rpartition(":")
    if not sep:
        raise ValueError(f"cannot read the answer {text!r}: write QUESTION:yes or QUESTION:no")
    key = ans.strip().lower()
    if key not in _YES and key not in _NO:
        raise ValueError(f"the answer in {text!r} must be yes or no, got {ans.strip()!r}")
    return parse_question(q, names), {**_YES, **_NO}[key]
