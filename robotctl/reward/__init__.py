"""Reward-function design (seed 000), pure: RF expressions (``expression``) and their tuning
(``tuning``: analytic, UPA, the proportions an exploration measured). Imports nothing above it."""
