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
  max_body_bytes: 67108864 # largest upload (a calibration with gain maps, a reference print); other bodies 64 KiB
  max_event_clients: 256   # GET /v1/events clients at once; more get 429
  download_slots: 4        # file downloads built (in memory) and sent at once; the others wait
  download_wait_s: 30      # ... this long, then get 503 downloads_busy with Retry-After
  download_send_timeout_s: 30  # a download's whole answer must arrive within this (+1 s per 100 kB), or it is cut
  session_hours: 12        # a browser login (HttpOnly cookie) lasts this long, and ends with the daemon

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
  # A real controller (protocol: firmware_protocol/PROTOCOL.md), over USB serial:
  #   backend: serial
  #   port: /dev/serial/by-id/usb-...-if00   # stable across replugs, unlike /dev/ttyACM0
  #   baud: 115200
  #   ack_timeout_ms: 100     # wait per attempt before re-sending (same seq)
  #   retries: 3
  #   heartbeat_ms: 200       # below the firmware's 1000 ms LED-off deadline
  #   reconnect_initial_ms: 100
  #   reconnect_max_ms: 2000
  # or over USB HID (same timing keys):
  #   backend: hid
  #   vid: 0x1209
  #   pid: 0x4c44
  #   serial: LR-0042         # only needed with several controllers
  #   report_id: 0            # 0: unnumbered reports
  #   report_size: 64         # data bytes per report

camera:
  backend: simulated
  width: 640
  height: 480
  bit_depth: 10
  frame_rate_hz: 0         # 0: render on demand
  exposure_us: 4000
  exposure_control: true   # false: a sensor whose exposure cannot be set
# A real camera (`appliance cameras` lists the devices and their stable by-id names):
#   backend: v4l2
#   device: /dev/v4l/by-id/usb-Vendor_Camera_SERIAL-video-index0
#   width: 1280
#   height: 800
#   fourcc: Y16              # GREY, Y16 or YUYV (its Y channel); MJPEG is refused
#   bit_depth: 12            # significant bits: 8 for GREY/YUYV, 10/12/16 for Y16
#   frame_rate_hz: 60
#   exposure_us: 4000        # manual exposure, set in 100 us steps
#   gain: 16                 # fixed, raw driver units; null only if the sensor has no gain
#   white_balance_k: null    # kelvin, colour sensors only
#   buffer_count: 2          # few buffers, few stale frames
#   stale_frame_count: 3     # dropped when the driver gives no timestamps (>= buffer_count + 1)
#   select_timeout_s: 1      # OpenCV's wait for a stalled camera, whole seconds
#   timestamp_latency_us: 0  # end of exposure to buffer timestamp (0 for start-of-frame stamps)
# Replaying a recording (numbered images, or a lossless FFV1 video):
#   backend: image_sequence
#   source: recording/frame%03d.png
#   width: 1280
#   height: 800
#   bit_depth: 12

# The simulated finger: as hard as real skin (speculars, cast shadows, noise, clipping).
simulator:
  seed: 1                  # sensor noise and skin texture
  finger_id: 1             # the finger's identity: seeds its ridge pattern
  pattern_class: auto      # auto (drawn from finger_id), arch, tented_arch, left_loop, right_loop, whorl
  finger_width_mm: 15.0
  finger_height_mm: 6.0
  distal_phalanx_length_mm: 16.0  # the rolled truth print's length from the tip's edge
  apex_height_mm: 2.0      # pose: height of the finger's top above z = 0
  tip_offset_mm: 4.0       # pose: fingertip's distance from the top image edge
  centre_x_mm: 0.0         # pose: finger's axis across the frame
  roll_deg: 0.0            # pose: roll about the finger's axis (+ turns the pad to +x)
  pitch_deg: 0.0           # pose: + lifts the tip towards the camera
  ridge_period_range_mm: [0.40, 0.55]  # ridge spacing on the skin varies between these
  ridge_amplitude_mm: 0.02
  albedo: 0.55
  albedo_variation: 0.2
  background_albedo: 0.15  # the plane behind the finger
  background_depth_mm: -25.0  # height of that plane (below the reference plane z = 0)
  reflectance: lambertian+specular   # lambertian, lambertian+specular, hk, hk+specular
  hk_parameter_set: A      # HK skin parameters (reflectance hk): A or B
  hk_sigma_q: 50.0         # HK single-scattering strength, albedo units per mm
  specular_strength: 0.35
  specular_variation: 0.3    # the oil film's patches: the lobe's strength varies by this
  specular_shininess: 40.0
  cast_shadows: true
  subsurface_blur_mm: 0.02  # light spreading under the skin, along it (sigma)
  camera_blur_px: 0.5      # lens and pixel area (sigma, pixels)
  exposure_gain: 0.8
  ambient_level: 0.03
  full_well_electrons: 12000.0
  read_noise_electrons: 6.0
  tremor_mm: 0.01          # sideways shake between frames (sigma per axis); about 0.01-0.05 held in the air
  motion: null             # a scripted finger for trying guidance and auto-capture, e.g.
  #   keyframes:             # offsets from the rest pose, mm (x right, y up, z toward the camera)
  #     - {at_s: 0, x_mm: 20}  # out of view: no_finger
  #     - {at_s: 2, x_mm: 5}   # drifting in from the right: move_left
  #     - {at_s: 3, z_mm: 4}   # too close: farther
  #     - {at_s: 4}            # at rest, still: ready
  #   magnification_per_mm: 0.03  # image growth per mm toward the camera
  #   defocus_px_per_mm: 1.2      # blur sigma per mm off the focal plane
  led_position_error_mm: 0.0  # as built: LEDs off their designed places, RMS per axis (0: as designed)
  led_intensity_error: 0.0    # as built: LEDs' brightness off the design, RMS share; calibrate to find both
  led_error_seed: 0           # one seed, one rig

capture:
  settle_ms: 2.0
  grab_timeout_s: 2.0      # longest wait for a frame beyond its exposure time
  queue_timeout_s: 60.0    # a capture still waiting after this fails (with the rig's fault, if any)
  led_level: 1.0
  lit_min_gain: 1.5
  checks:                  # a capture failing one of these is rejected with its own reason
    finger_min_contrast: 2.0            # finger's LED light over the background's, at least
    finger_min_area_fraction: 0.08      # smallest finger area, fraction of the image
    finger_max_offset_fraction: 0.5     # largest centroid offset from the centre, fraction of half-size
    saturation_level_fraction: 0.98     # at or above this fraction of full scale a pixel is saturated
    finger_max_saturated_fraction: 0.05 # largest saturated fraction of the finger in any LED frame
    finger_min_signal_fraction: 0.05    # smallest median LED light on the finger, fraction of full scale
    led_direction_tolerance_deg: 25.0   # frame's brightness shift vs its LED's azimuth; below half the LED spacing
    led_min_shift_px: 0.5               # smaller shifts say nothing about the LED's side
    room_light_max_change: 0.2          # relative change of the ambient level, before to after the LED frames
    room_light_floor_fraction: 0.003    # ambient changes below this fraction of full scale are ignored
    motion_max_fraction: 0.005          # largest fraction of the image differing between the ambient frames
    motion_noise_sigmas: 6.0            # a pixel differs if by this many noise sigmas

pipeline:
  shadow_fraction: 0.06
  saturation_fraction: 0.98
  specular_rejection: true
  specular_cone_deg: 20.0    # below half the LEDs' angle from the view axis (22.5 for a 45 deg ring)
  specular_lobe: true        # measure the skin's lobe inside the cone, take it out, solve again
  near_light_iterations: 3
  nominal_height_mm: 0.0     # finger rest height; the start of the residual fit
  depth_anchor: residual     # residual | nominal
  integration: dct-pcg       # dct-pcg | preview | multigrid | direct
  threads: 0                 # threads of the reconstruction; 0: one per core the process may use
  register_frames: true      # find the finger's moves between the LED frames and undo them
  max_leds: 64               # folders with more LED images are refused before any is read

# The verdict on every print (quality.verdict: accept, or retry with named reasons).
# NFIQ 2 comes from NIST's implementation (nbis-py, x86-64 only); without it the score is
# null, /v1/status says so, and the verdict rests on the other limits.
quality:
  min_nfiq2: 30               # smallest NFIQ 2 score (0-100) accepted; 0: reported, never required
  min_usable_area_mm2: 50     # smallest print area whose ridges run one way
  max_unsolved_fraction: 0.05 # largest fraction of the finger with fewer than three valid LEDs
  min_leds_per_pixel: 4       # fewer LEDs at a pixel leave no redundancy
  max_few_leds_fraction: 0.25 # largest fraction of the finger lit by fewer than min_leds_per_pixel
  max_motion_fraction: 0.002  # image fraction changed between the ambient frames (capture.checks rejects above 0.005)
  match_threshold: 40         # Bozorth3 score at or above which `match` and /verify say "match"

# Identity written into the ISO/IEC 19794-4 and ANSI/NIST-ITL records.
interchange:
  originating_agency: APPLIANCE   # ANSI/NIST-ITL ORI (1.008) and SRC (14.004)
  destination_agency: AFIS        # DAI (1.007)
  transaction_type: CAR           # TOT (1.004)
  capture_device_id: 0            # in 19794-4 and 19794-2 records, 0-4095 (12 bits); 0 = not reported
  device_make: fingerprint-appliance   # 14.904 MMS make, model and serial number
  device_model: contactless-ps
  device_serial: unknown

# WS-BD (NIST SP 500-288, OASIS WS-Biometric Devices 1.0): the standard biometric
# web-service sensor interface, served beside the REST API over the same captures.
wsbd:
  enabled: true
  prefix: /wsbd              # e.g. http://127.0.0.1:8321/wsbd/info
  namespace: http://docs.oasis-open.org/bioserv/ns/wsbd-1.0   # or urn:oid:2.16.840.1.101.3.9.3.1 (SP 500-288 v1), http://docs.oasis-open.org/biometrics/ns/ws-bd-1.0 (2014 drafts)
  inactivity_timeout_s: 600  # an unused session is dropped after this
  maximum_sessions: 16
  auto_drop_lru_sessions: true   # when full, registering drops the least recently used session
  lock_stealing_prevention_s: 10 # the lock can be stolen only from a holder idle this long
  initialization_timeout_s: 10   # initialize waits this long for the rig to come up
  capture_timeout_s: 30          # capture waits this long for its frames, then sensorTimeout
  post_acquisition_processing_s: 2  # advertised: capture to downloadable result
preview:                   # live preview while no capture runs and a client watches
  frame_rate_hz: 15        # at most
  width: 320               # served (downscaled) width, pixels
  jpeg_quality: 80
  led_level: 0.25          # every LED at this level: a usable picture without glare
  idle_s: 2.0              # stops this long after the last client asked
  max_stream_clients: 8    # MJPEG streams at once; more get 429
  send_timeout_s: 2.0      # an MJPEG client slower than this per frame is dropped

placement:                 # guidance from each preview frame
  max_offset_mm: 2.0       # fingertip pad centre within this of the image centre
  finger_width_mm: 13.0    # apparent width at the working height (wider: farther, narrower: closer)
  width_tolerance: 0.15    # relative
  min_sharpness: 0.02      # least band-passed ridge contrast of a focused finger
  max_speed_mm_s: 2.0      # faster: hold_still
  min_contrast: 2.0        # finger over background brightness
  min_coverage: 0.02       # less of the frame is no finger
  auto_capture_hold_s: null  # capture once ready has held this long; null: on request only
