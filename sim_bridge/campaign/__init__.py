"""Monte Carlo campaigns (issue 7): `usv-sim campaign`, see docs/campaigns.md."""

from sim_bridge.campaign.runner import (
    DEFAULT_BATCH_SIZE,
    SEA_STATES,
    BatchJob,
    BatchResult,
    CampaignResult,
    CampaignSpec,
    run_batch,
    run_campaign,
    run_one,
)
from sim_bridge.campaign.uncertainty import MAX_UNCERTAINTY, draw_factors, perturbed_params

__all__ = [
    "DEFAULT_BATCH_SIZE", "MAX_UNCERTAINTY", "SEA_STATES", "BatchJob", "BatchResult",
    "CampaignResult", "CampaignSpec", "draw_factors", "perturbed_params", "run_batch",
    "run_campaign", "run_one",
]
