"""plannable's Meta-World worker: one Meta-World v3 env served over stdin/stdout.

Run it as ``python -m plannable_metaworld``; the wire format is described in
``docs/worker-protocol.md``. Importing this package is cheap on purpose: the
heavy imports (numpy, mujoco, metaworld) happen in ``__main__`` after
``MUJOCO_GL`` is set.
"""

__version__ = "0.1.0"
