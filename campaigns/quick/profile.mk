# `make figures PROFILE=quick`: every figure and test at small scale, in a few minutes.
DATASET_N := 4000
VAE_EPOCHS := 16
BETAVAE_EPOCHS := 16
CAMPAIGNS := sim
