"""Command-line tools of siamtpn_core."""
