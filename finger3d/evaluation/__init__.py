"""Evaluation: NBIS matching (``matching``), verification metrics (``metrics``), protocols and
pair lists (``protocols``), the paper's matching experiments (``verification``) and the report
(``report``). ``reconstruction`` (reconstruction accuracy) belongs to the network module.

Submodules are imported on use; importing this package is cheap.
"""
