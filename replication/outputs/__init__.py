"""The documents: what produced the results (:mod:`.provenance`), the Markdown report
(:mod:`.report`), the figures (:mod:`.figures`, a package, one module per kind), Rerun
recordings and their layouts (:mod:`.recording`, :mod:`.blueprint`, :mod:`.scene`,
:mod:`.series`), videos of greedy rollouts (:mod:`.video`), the viewer (:mod:`.viewer`) and
JupyterLab with the project's settings (:mod:`.lab`)."""
