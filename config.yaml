# Default configuration of the fingerprint capture appliance.
# It selects the simulated rig, so the service runs on a laptop with no hardware.
# Every key can be overridden from the environment: APPLIANCE_<SECTION>__<KEY>,
# e.g. APPLIANCE_API__PORT=9000.

api:
  host: 127.0.0.1          # loopback only by default
  port: 8321
  unix_socket: null        # a path serves on a unix socket instead of host:port
  queue_size: 4            # captures that may wait behind the running one
  keys_file: api-keys.json # hashed API keys, managed with `appliance keys`; none means loopback only
  max_body_bytes: 67108864 # largest request body (a calibration with gain maps)

store:
  path: captures           # state directory (relative paths are relative to the working directory)
  keep_captures: 200
  max_bytes: 2147483648    # oldest captures go while the store is bigger
  max_age_hours: 24        # fingerprints are biometric data: keep them no longer than needed
  min_free_bytes: 67108864 # a capture fails with storage_full rather than fill the disk
  encryption_key_file: null  # 32-byte key file: encrypt every stored file with AES-256-GCM

daemon:
  stop_timeout_s: 10       # SIGTERM: longest wait for the running capture
  hardware_stall_s: 60     # no watchdog ping once the hardware thread is stuck this long
  retention_interval_s: 60

rig:
  pixel_pitch_mm: 0.04     # pixel size on the reference plane z = 0
  light_model: near        # near: LEDs by position; distant: by direction
  leds:
    count: 7
    distance_mm: 35.0      # from the origin (optical axis on the reference plane)
    elevation_deg: 45.0
    azimuth_offset_deg: 0.0
    intensity: 1.0
    anisotropy: 0.0

leds:
  backend: simulated
  latency_ms: 0.2

camera:
  backend: simulated
  width: 640
  height: 480
  bit_depth: 10
  frame_rate_hz: 0         # 0: render on demand

# The simulated finger: as hard as real skin (speculars, cast shadows, noise, clipping).
simulator:
  seed: 1
  finger_width_mm: 15.0
  finger_height_mm: 6.0
  apex_height_mm: 2.0
  tip_offset_mm: 4.0
  ridge_period_mm: 0.45
  ridge_amplitude_mm: 0.02
  albedo: 0.55
  albedo_variation: 0.2
  reflectance: lambertian+specular
  specular_strength: 0.35
  specular_shininess: 40.0
  cast_shadows: true
  subsurface_blur_mm: 0.02
  exposure_gain: 0.8
  ambient_level: 0.03
  full_well_electrons: 12000.0
  read_noise_electrons: 6.0

capture:
  settle_ms: 2.0
  grab_timeout_s: 2.0
  led_level: 1.0
  lit_min_gain: 1.5

pipeline:
  shadow_fraction: 0.06
  saturation_fraction: 0.98
  specular_rejection: true
  near_light_iterations: 3
  nominal_height_mm: 0.0
