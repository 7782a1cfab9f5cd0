"""Prefect flows: the study DAG, wired from tasks/."""
