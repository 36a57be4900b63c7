"""Benchmark runner: methods, paper presets, a resumable job runner, tables and figures."""
