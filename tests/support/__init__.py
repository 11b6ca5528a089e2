"""Helpers the tests of several modules share (no tests here)."""
