# Settings v2 (leakgym/PipeInspection-v2): what differs from v1 (configs/env/v1.yaml, itself over the v0 defaults).
# An env built with version="v2" starts from the v0 defaults, applies v1.yaml, then this
# file, then the user's config and keyword overrides. The physics and the task are v1's.
# It changes results (in the last bit of some detector outputs, and in the final
# observation of a robot whose episode ends within a decision), a rounding change: since 0.2.0 an implementation option,
# not a new task version; v1 stays as it was.
episode:
  batch_invariant: true   # a sub-env of any vector env plays the episodes of a single env, bit for bit
