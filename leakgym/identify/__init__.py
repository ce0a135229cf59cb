"""System identification of the drum and the noise model from recordings, and the env config overlay it yields.

- :mod:`.sensor`: the force sensors' reading chain (Eq. 13 then the FSR model) applied to a trace;
- :mod:`.drum`: the drum from impulse responses (Sec. IV-A's second-order fits, then
  nonlinear least squares on the full model, with Jacobian intervals);
- :mod:`.noise`: the noise model from leak-free runs (Welch spectra, Whittle likelihood);
- :mod:`.synthetic`: simulated recordings with known ("hidden") parameters, for round trips;
- :mod:`.pipeline`: both fits from a set of recordings, the overlay YAML and the report;
- :mod:`.cli`: ``train.py identify``.
"""
