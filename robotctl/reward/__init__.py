"""Reward-function design (seed 000): RF expressions, their tuning (analytic, UPA, Dynamic-UPA)
and the Khepera experiments built on them."""
