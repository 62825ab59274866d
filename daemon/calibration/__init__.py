"""A calibration's life after its session: stored, restored, bound to the headset's world, watched for drift by check presses, refined by them, and a grip profile per user."""
