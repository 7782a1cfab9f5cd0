"""Prefect tasks over posekit: resolve inputs, call posekit, write through the store."""
