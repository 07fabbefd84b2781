"""Scripted sessions and studies on top of the daemon: the paper's session protocols
(``session``), the multi-seed experiment runner (``experiment``), results tables
(``results``) and figures (``plots``, ``plot_data``)."""
