# `make figures PROFILE=quick`: every figure and test at small scale, in a few minutes.
DATASET_N := 4000
VAE_EPOCHS := 5
BETAVAE_EPOCHS := 10
CAMPAIGNS := sim
