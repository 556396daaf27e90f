"""torchrl_mural: TorchRL components for MURAL (Li et al., ICML 2021, https://arxiv.org/abs/2107.07184).

Outcome-driven reinforcement learning from success examples, with uncertainty-aware rewards computed by
conditional normalized maximum likelihood (CNML) and its meta-learned amortisation (meta-NML).
"""

from __future__ import annotations

__version__ = "0.1.0"
