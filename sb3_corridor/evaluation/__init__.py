"""Evaluation: run policies on fixed seed lists, summarise metrics, print tables."""
