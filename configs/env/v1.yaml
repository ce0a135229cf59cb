# PipeInspection-v1: what differs from v0 (the defaults in configs/env/default.yaml).
# An env built with version="v1" (as gym.make("leakgym/PipeInspection-v1") does) starts from
# the v0 defaults, applies this file, then the user's config and keyword overrides.
# Every change here alters results, which is why it is a new version; v0 stays as it was.
{}
