"""The command line and the other entry points of the toolkit.

* :mod:`.cli` -- the ``ilc-opt`` command (:func:`~ilc_opt.commands.cli.main`, the console
  script); its subcommands ``update`` (:mod:`.update`), ``sweep`` (:mod:`.sweep`) and
  ``bench`` (:mod:`.bench`, the performance harness) live in their own modules;
* :mod:`.notebook` -- helpers shared by the example notebooks.

The top of the generic package: it imports every layer below and no domain (the benchmark
loads its study from the problem file shipped with the package).
"""

__all__: list[str] = []
