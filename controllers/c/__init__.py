"""The bridge to the compiled C99 loop: its sources, the builder, the ctypes binding, the harness.

* ``controllers/c/*.c``, ``gpcgen.h``: the hand-written loop (public header ``gpcgen.h``);
* :mod:`controllers.c.build`: compile the loop and the generated model code (cached by content);
* :mod:`controllers.c.binding`: :class:`~controllers.c.binding.CLibrary` and
  :class:`~controllers.c.binding.CLoop`, the loop stepped from Python;
* :mod:`controllers.c.harness`: the closed loop written in C (``harness.c``) against a generated
  plant, the ``--backend c`` of the simulation engine;
* :mod:`controllers.c.bench`: ``gpcgen bench controller --backend c``;
* :mod:`controllers.c.precision`: the loop in single against double precision on a robot case.
"""
