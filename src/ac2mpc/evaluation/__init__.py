"""Rollouts, traces, metrics and figures."""
