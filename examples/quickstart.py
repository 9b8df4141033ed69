import lugre_torch as lt

plant = lt.PlantConfig()  # Table 1 as identified (nominal) and the stage it drifted to (true), 2 kHz
loop = plant.loop(lt.Sensors(), lt.Controller())  # encoder, alpha-beta filter, PI velocity + P position loop
region = lt.RegionConfig.preset("start", n_train=8, n_heldout=2, max_epochs=5)  # eq 42 motion starts
train, heldout = lt.record(loop, region), lt.record(loop, region, heldout=True)  # closed loop, no compensation
cfg = lt.TrainConfig(plant=plant, region=region)  # init 'identified': LuGre re-identified, nets on top
result = lt.fit(cfg, records=(train, heldout))  # Levenberg-Marquardt by autograd through eq 15 and 1/(Js+B)
print(f"E = {result.history['cost'][-1]:.4g} (mm/s)^2 after {result.epochs} epochs ({result.stop_reason})")

cmd = lt.make_command("sin_0.4pi", lt.time_grid(2.0, plant.dt))  # Table 4's command, 40 sin(0.4 pi t) mm/s
comps = [lt.Compensator("none"), lt.Compensator("mbnn_start")]  # the same loop without and with the MBNN
arrays = lt.pair_arrays(result.model, result.model)  # the network in the compiled 2 kHz loop
res = lt.run_closed_loop(loop, [cmd.v] * 2, [cmd.a] * 2, [cmd.x] * 2, comps, arrays)
for i, comp in enumerate(comps):
    print(comp.kind, lt.indices(res.t, res.v_ref[i], res.v[i], (0.0, 1.0)))  # Emax, Erms (mm/s), eqs 43-44
