"""The throw-into-a-basket environment plugin (skill ``throw``): a planar hand throws a ball into
an open basket whose rim centre sits at the task's (distance, height). The MuJoCo scene, its
perturbations and streams, the demonstration, and the experiment comparing the global model with
LWR and nearest over the task plane."""
