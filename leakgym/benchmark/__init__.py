"""The benchmark protocol for speed policies: fixed held-out sections, standard metrics, leaderboard rows.

- :mod:`leakgym.benchmark.protocol`: :class:`~leakgym.benchmark.protocol.BenchmarkProtocol`
  (env id, sections, detector), :func:`~leakgym.benchmark.protocol.evaluate_agent` for any
  agent (an SB3 model, a batched or a single-observation callable),
  :func:`~leakgym.benchmark.protocol.leaderboard_row` and
  :func:`~leakgym.benchmark.protocol.write_row`;
- :mod:`leakgym.benchmark.metrics`: the per-episode results and the standard metrics
  (return, recall, effective speed, false alarms per km, angle error of the found leaks);
- :mod:`leakgym.benchmark.rollout`: the batched episode loop on an env's core;
- :mod:`leakgym.benchmark.aggregate`: the aggregate across training seeds with rliable's
  metrics (IQM, optimality gap, probability of improvement) and bootstrap intervals; it
  needs the ``benchmark`` extra (``pip install leakgym[benchmark]``).

A third-party agent enters with::

    from leakgym.benchmark.protocol import BenchmarkProtocol, evaluate_agent, leaderboard_row, write_row

    protocol = BenchmarkProtocol()
    results = evaluate_agent(my_policy, protocol, batched=True)   # my_policy(obs (N, D)) -> (N, 1)
    write_row(leaderboard_row("my-agent", results, protocol, training_seed=0, kind="third-party"),
              "benchmarks/results/leaderboard")

Nothing is imported here: every import names the module that defines the name.
"""
