"""``python -m torchrl_dadp.pretrained``: the pretrained bundles' command line (export, evaluate).

A package's ``__main__``, so that the package imported first by ``torchrl_dadp`` (``loading``
reads bundles) is the one the command runs: one ``PretrainedBundle`` class, and no runpy warning
about a module found in ``sys.modules`` before its execution.
"""

from torchrl_dadp.pretrained.cli import main

raise SystemExit(main())
