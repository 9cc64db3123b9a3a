# The paper profile: what `make figures` builds by default.
DATASET_N := 10000
VAE_EPOCHS := 25
BETAVAE_EPOCHS := 40
CAMPAIGNS := sim sim-rbf
