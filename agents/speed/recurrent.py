"""One deterministic decision of a trained model for a batch of robots, an LSTM state carried between calls."""

from __future__ import annotations

import numpy as np


def is_recurrent(model) -> bool:
    """Whether ``model``'s policy holds an LSTM state (sb3-contrib's recurrent policies)."""
    return hasattr(getattr(model, "policy", None), "lstm_actor")


class ModelStep:
    """``step(obs (N, D), episode_start (N,)) -> actions (N, 1)``: ``model.predict``,
    deterministic.

    A feed-forward model needs nothing else. A recurrent model gets back the LSTM state of
    its previous call, zeroed for the rows whose episode starts (sb3-contrib resets it where
    ``episode_start`` is true), as it was trained: its memory is of the current episode only.
    The first call, and a call with a batch of another size (new episodes), start from zero
    states. Without ``episode_start`` a call continues every row's episode.

    Parameters
    ----------
    model : SB3 model
    """

    def __init__(self, model) -> None:
        self.model = model
        self.recurrent = is_recurrent(model)
        self.state: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the LSTM state: the next call starts every row's episode."""
        self.state = None

    def __call__(self, obs: np.ndarray, episode_start=None) -> np.ndarray:
        if not self.recurrent:
            return self.model.predict(obs, deterministic=True)[0]
        n = obs.shape[0]
        if self.state is not None and self.state[0].shape[1] != n:
            self.state = None
        if self.state is None:
            starts = np.ones(n, dtype=bool)
        elif episode_start is None:
            starts = np.zeros(n, dtype=bool)
        else:
            starts = np.asarray(episode_start, dtype=bool).reshape(n)
        actions, self.state = self.model.predict(obs, state=self.state, episode_start=starts, deterministic=True)
        return actions


__all__ = ["ModelStep", "is_recurrent"]
