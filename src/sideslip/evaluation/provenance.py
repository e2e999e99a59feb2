"""Which data trained a model, and what it may then be scored on: the one policy of the single
(``evaluate``) and the fleet (``evaluate-fleet``) commands.

A trained artifact stores where its training drives came from and the split it was trained
with (``training_info["data"]``, ``["split"]``, written by ``train``). Scored on the test split
of that same split, the model sees none of its training samples; scored on every sample
(``--split all``), it would score the samples it was trained on wherever the scored paths and
its training data share drives: :meth:`Provenance.check_scored` refuses that. ``--split all``
likewise refuses to fit a learned observer on the samples it scores
(:func:`check_nothing_fitted`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .split import SplitConfig


def overlaps(data: str | Path, scored: str | Path) -> bool:
    """Whether the paths ``data`` and ``scored`` share drives: the same path, or one inside
    the other (resolved)."""
    a, b = Path(data).resolve(), Path(scored).resolve()
    return a == b or a in b.parents or b in a.parents


@dataclass(frozen=True)
class Provenance:
    """A model's training data (the path ``train`` read; None: not stored) and its split."""

    data: str | None
    split: SplitConfig | None

    @classmethod
    def of(cls, training_info: Mapping[str, Any]) -> Provenance:
        """From an artifact's ``training_info`` (empty for a model trained elsewhere)."""
        split = training_info.get("split")
        return cls(training_info.get("data") or None,
                   SplitConfig.from_dict(split) if split else None)

    def trained_on(self, scored: Iterable[str | Path]) -> bool:
        """Whether any of the ``scored`` paths shares drives with the training data."""
        return self.data is not None and any(overlaps(self.data, p) for p in scored)

    def check_scored(self, model: str | Path, part: str, scored: Iterable[str | Path]) -> None:
        """ConfigError where ``part="all"`` would score the model's own training drives."""
        if part == "all" and self.trained_on(scored):
            raise ConfigError(f"{model} was trained on the train split of {self.data}: "
                              "--split all would score its training samples; score its test "
                              "split (--split test) or other drives")

    def split_or(self, default: SplitConfig) -> SplitConfig:
        """The split the model was trained with (its test split is then unseen), else
        ``default``."""
        return self.split or default


def nothing_fitted_error(name: str) -> ConfigError:
    """The refusal of fitting ``name`` (an observer that learns from data) on the samples
    that ``--split all`` scores."""
    return ConfigError(f"--split all scores every sample, so nothing may be fitted on them, "
                       f"and {name} learns from data: score its test split (--split test), "
                       "fit it on other drives (--train DATA), or score a trained model "
                       "(--model FILE)")


def check_nothing_fitted(name: str, learns: bool, part: str) -> None:
    """ConfigError where ``part="all"`` would fit ``name`` (``learns``: it learns from data)
    on the samples it scores."""
    if part == "all" and learns:
        raise nothing_fitted_error(name)
