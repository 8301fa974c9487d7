"""The documents: what produced the results (:mod:`.provenance`), the Markdown report
(:mod:`.report`), Rerun recordings and their layouts (:mod:`.recording`), the viewer
(:mod:`.viewer`) and JupyterLab with the project's settings (:mod:`.lab`). Figures are
:mod:`replication.figures`."""
