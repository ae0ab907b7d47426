"""Readers and writers: the boundary where files become arrays and OSErrors become typed errors."""
