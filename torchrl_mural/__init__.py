"""torchrl_mural: TorchRL components for MURAL (Li et al., ICML 2021, https://arxiv.org/abs/2107.07184).

Outcome-driven reinforcement learning from success examples, with uncertainty-aware rewards computed by
conditional normalized maximum likelihood (CNML) and its meta-learned amortisation (meta-NML).
"""
from __future__ import annotations

__version__ = "0.1.0"

# MetaNML.fit runs objectives.meta_nml.meta_train, which registers itself when imported: importing it here makes
# every `import torchrl_mural.<anything>` complete while no module of nml/ imports a layer above it.
from torchrl_mural import objectives as _objectives  # noqa: E402,F401
