"""Reproduction of every experiment of Sakaguchi's paper: ``taifric paper`` (see cli.py)."""
