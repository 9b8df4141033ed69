# Records made by running the region's commands on the simulated plant (learning.records.record).
kind: simulated
name: simulated
