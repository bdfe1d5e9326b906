"""One-pass evaluation (OPE) as the OTB/UAV123 toolkits define it, peers, and reports."""
