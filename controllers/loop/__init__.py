"""The loop contract and its two twins: the compiled C loop and its numpy reference.

* :mod:`controllers.loop.model`: :class:`~controllers.loop.model.ModelSpec` and
  :class:`~controllers.loop.model.LoopSettings`, what both twins are given, with their checks;
* :mod:`controllers.loop.reference`: :class:`~controllers.loop.reference.ReferenceLoop`, the numpy
  twin of ``gpcgen_step``;
* :mod:`controllers.loop.build`: compiles the C library (``controllers/clib/``) with the generated
  model code, cached by content;
* :mod:`controllers.loop.binding`: the compiled loop stepped from Python through ctypes;
* :mod:`controllers.loop.precision`: the settings of a single-precision build.
"""
