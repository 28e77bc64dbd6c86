"""Controllers: the VIP distance filter and the follow law. Values in, values out; no links."""
from controllers.follow import FollowController, offset_band, target_offset
from controllers.kalman import REJECT_REASONS, VipFilter, process_noise

__all__ = ["VipFilter", "FollowController", "offset_band", "target_offset", "process_noise", "REJECT_REASONS"]
