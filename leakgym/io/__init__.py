"""File input and output, one job per module.

- :mod:`leakgym.io.errors`: the exceptions (:class:`~leakgym.io.errors.CheckpointError`,
  :class:`~leakgym.io.errors.OutputError`, :class:`~leakgym.io.errors.OutputBusyError`);
- :mod:`leakgym.io.atomic`: atomic writes (a temporary sibling, fsynced, moved into place);
- :mod:`leakgym.io.jsonfiles`: JSON written atomically, canonical JSON for checksums;
- :mod:`leakgym.io.arrays`: ``.npy`` files without pickles;
- :mod:`leakgym.io.integrity`: SHA-256 digests and zip CRC-32 checks;
- :mod:`leakgym.io.locks`: one writer per output;
- :mod:`leakgym.io.owner`: who owns an output and whether it still runs;
- :mod:`leakgym.io.failpoints`: fault injection for the tests.

Nothing is imported here: every import names the module that defines the name.
"""
