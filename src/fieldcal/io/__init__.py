"""Readers: the boundary where files become arrays and OSErrors become typed errors.

:mod:`~fieldcal.io.formats` tells a log's format and hands it to its reader, each returning a
:class:`~fieldcal.recording.Recording`; :mod:`~fieldcal.io.files` opens inputs and writes
outputs safely (never over an input, never half-written).
"""
