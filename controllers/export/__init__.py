"""``gpcgen export``: one GPC of a scenario as a firmware folder that builds with a C99 compiler alone.

Modules: :mod:`controllers.export.case` (what an export is made of, choosing the controller),
:mod:`controllers.export.cdata` (numbers and arrays as C), :mod:`controllers.export.config_writer`
(``controller_config.h/.c`` and the example's data from the templates in ``templates/``),
:mod:`controllers.export.measure` (code size and stack per file), :mod:`controllers.export.folder`
(the folder, written whole). The format and the call sequence: ``docs/export.md``.
"""
