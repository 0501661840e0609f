"""Feature optimisation from video (thesis ch. 4): patch sets from tracked corners, parametric HOG and
SIFT, the eq. 4.2 objective and its search, and the two-domain evaluation."""
