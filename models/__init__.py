"""Model files of uam_drake, reached as ``package://uam_drake/...``.

This folder is installed as the ``uam_drake.models`` package data; see
:mod:`uam_drake.model`.
"""
