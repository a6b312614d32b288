"""Gymnasium environments: ``lasersam/Repeat-v0`` and the reference policy."""
