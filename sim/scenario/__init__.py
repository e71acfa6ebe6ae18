"""The scenario: its schema (config.py), resource caps (bounds.py), the built-in files
(scenario_files.py), the references and their feasibility.
"""
