set -x
cd /tmp/diag
CH=/work/main/build/chimera
for shift in "trans data.forward_m=0.25 data.turn_deg=5" "rot data.forward_m=0.1 data.turn_deg=10" "full data.forward_m=0.25 data.turn_deg=10"; do
  set -- $shift; name=$1; shift
  [ -f $name.h5 ] || $CH simulate --config /work/main/configs/repro-h100.yaml data.odometry_error.scale_std=0.02 data.odometry_error.turn_scale_std=0.02 data.odometry_error.yaw_drift_std=0.005 data.odometry_error.rot_per_rad=0.03 data.odometry_error.rot_per_m=0.005 data.odometry_error.trans_per_m=0.03 data.odometry_error.trans_per_rad=0.005 model.encoder.odom_scale_m=0.1 model.encoder.odom_scale_deg=5 model.teacher.timestep_index=age train.timestep_offset_max=400 data.episodes=40 data.episode_length=200 data.alt_per_episode=200 data.split=test "$@" data.out=$name.h5 data.seed=777 > sim-$name.log 2>&1
  $CH eval --config /work/main/configs/repro-h100.yaml data.odometry_error.scale_std=0.02 data.odometry_error.turn_scale_std=0.02 data.odometry_error.yaw_drift_std=0.005 data.odometry_error.rot_per_rad=0.03 data.odometry_error.rot_per_m=0.005 data.odometry_error.trans_per_m=0.03 data.odometry_error.trans_per_rad=0.005 model.encoder.odom_scale_m=0.1 model.encoder.odom_scale_deg=5 model.teacher.timestep_index=age train.timestep_offset_max=400 data.test=$name.h5 eval.split=test "eval.seq_lens=[200]" eval.save_predictions=true eval.out=eval-$name "eval.checkpoints=[/tmp/E/packs/both/teacher,/tmp/E/packs/pretrained-long/teacher,/tmp/E/packs/world-scale/teacher]" train.device=cpu > eval-$name.log 2>&1
  python3 /work/main/scripts/prior_baseline.py eval-$name/predictions.h5 --markdown > prior-$name.md 2>&1
done
