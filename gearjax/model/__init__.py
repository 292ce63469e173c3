"""The gearbox model: gear geometry (`geometry`), contact lines (`contact`), mesh
stiffness (`stiffness`), tooth friction (`friction`), tooth faults (`faults`), the
parameter pytrees (`gearbox`), the equations of motion (`dynamics`), the linear model
(`modal`) and its time integration (`simulate`). The documentation's "The model" pages
describe each."""
