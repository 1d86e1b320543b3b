header:
    particle_object: 'MULTIPLE'
    particle_type: 'MULTIPLE'
data:
  - _index: 1
    particle_object: AdcpaMGliderInstrumentParticle
    particle_type: adcpa_m_glider_instrument
    internal_timestamp: 3535202174.300000
    firmware_version: 34
    firmware_revision: 11
    sysconfig_frequency: 600
    sysconfig_beam_pattern: 1
    sysconfig_sensor_config: 0
    sysconfig_head_attached: 1
    sysconfig_vertical_orientation: 0
    sysconfig_beam_angle: 2
    sysconfig_beam_config: 4
    data_flag: 0
    lag_length: 13
    num_beams: 4
    num_cells: 15
    pings_per_ensemble: 10
    cell_length: 200
    blank_after_transmit: 88
    signal_processing_mode: 1
    low_corr_threshold: 64
    num_code_repetitions: 9
    percent_good_min: 0
    error_vel_threshold: 2000
    time_per_ping_minutes: 0
    time_per_ping_seconds: 0.0000000000000000
    coord_transform_type: 3
    coord_transform_tilts: 1
    coord_transform_beams: 1
    coord_transform_mapping: 1
    heading_alignment: 0
    heading_bias: 0
    sensor_source_speed: 0
    sensor_source_depth: 0
    sensor_source_heading: 0
    sensor_source_pitch: 0
    sensor_source_roll: 0
    sensor_source_conductivity: 1
    sensor_source_temperature: 0
    sensor_available_speed: 0
    sensor_available_depth: 0
    sensor_available_heading: 0
    sensor_available_pitch: 0
    sensor_available_roll: 0
    sensor_available_conductivity: 0
    sensor_available_temperature: 0
    bin_1_distance: 297
    transmit_pulse_length: 197
    reference_layer_start: 80
    reference_layer_stop: 160
    false_target_threshold: 50
    low_latency_trigger: 0
    transmit_lag_distance: 22
    system_bandwidth: 0
    serial_number: 223
    ensemble_number: 1
    real_time_clock: [12, 1, 10, 16, 36, 14, 30]
    ensemble_start_time: 3535202174.3000001907348633
    ensemble_number_increment: 0
    bit_result_demod_1: 0
    bit_result_demod_0: 0
    bit_result_timing: 0
    speed_of_sound: 1520
    transducer_depth: 0
    heading: 33710
    pitch: 2739
    roll: -149
    salinity: 32
    temperature: 2100
    mpt_minutes: 51
    mpt_seconds: 0.9500000000000000
    heading_stdev: 0
    pitch_stdev: 31
    roll_stdev: 15
    adc_transmit_current: 0
    adc_transmit_voltage: 10
    adc_ambient_temp: 0
    adc_pressure_plus: 0
    adc_pressure_minus: 0
    adc_attitude_temp: 0
    adc_attitude: 0
    adc_contamination_sensor: 0
    bus_error_exception: 0
    address_error_exception: 0
    illegal_instruction_exception: 0
    zero_divide_instruction: 0
    emulator_exception: 0
    unassigned_exception: 0
    watchdog_restart_occurred: 0
    battery_saver_power: 0
    pinging: 0
    cold_wakeup_occurred: 0
    unknown_wakeup_occurred: 0
    clock_read_error: 0
    unexpected_alarm: 0
    clock_jump_forward: 0
    clock_jump_backward: 0
    power_fail: 0
    spurious_dsp_interrupt: 0
    spurious_uart_interrupt: 0
    spurious_clock_interrupt: 0
    level_7_interrupt: 0
    pressure: 0
    pressure_variance: 0
    water_velocity_east: [23, 23, 45, 110, 68, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_north: [-62, -62, -53, -27, -17, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_up: [84, 84, 84, 86, 53, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    error_velocity: [0, 0, 0, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    correlation_magnitude_beam1: [106, 126, 106, 89, 66, 49, 40, 34, 24, 17, 15, 12, 0, 0, 0]
    correlation_magnitude_beam2: [98, 128, 110, 92, 77, 59, 38, 37, 24, 20, 16, 12, 0, 0, 0]
    correlation_magnitude_beam3: [105, 112, 73, 43, 18, 13, 11, 0, 0, 0, 0, 0, 0, 0, 0]
    correlation_magnitude_beam4: [106, 106, 121, 105, 65, 41, 44, 36, 29, 29, 19, 17, 15, 14, 13]
    echo_intensity_beam1: [114, 96, 84, 74, 73, 71, 68, 68, 68, 68, 67, 67, 67, 66, 66]
    echo_intensity_beam2: [116, 104, 93, 76, 73, 73, 71, 69, 69, 69, 68, 68, 68, 68, 67]
    echo_intensity_beam3: [110, 83, 73, 68, 64, 63, 62, 60, 60, 60, 59, 60, 61, 59, 59]
    echo_intensity_beam4: [107, 81, 73, 65, 62, 62, 62, 61, 61, 60, 61, 60, 61, 60, 60]
    percent_good_3beam: [0, 0, 20, 100, 40, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_transforms_reject: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_bad_beams: [0, 0, 0, 0, 60, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100]
    percent_good_4beam: [100, 100, 80, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  - _index: 2
    particle_object: AdcpaMGliderInstrumentParticle
    particle_type: adcpa_m_glider_instrument
    internal_timestamp: 3535202175.940000
    firmware_version: 34
    firmware_revision: 11
    sysconfig_frequency: 600
    sysconfig_beam_pattern: 1
    sysconfig_sensor_config: 0
    sysconfig_head_attached: 1
    sysconfig_vertical_orientation: 0
    sysconfig_beam_angle: 2
    sysconfig_beam_config: 4
    data_flag: 0
    lag_length: 13
    num_beams: 4
    num_cells: 15
    pings_per_ensemble: 10
    cell_length: 200
    blank_after_transmit: 88
    signal_processing_mode: 1
    low_corr_threshold: 64
    num_code_repetitions: 10
    percent_good_min: 0
    error_vel_threshold: 2000
    time_per_ping_minutes: 0
    time_per_ping_seconds: 0.0000000000000000
    coord_transform_type: 3
    coord_transform_tilts: 1
    coord_transform_beams: 1
    coord_transform_mapping: 1
    heading_alignment: 0
    heading_bias: 0
    sensor_source_speed: 0
    sensor_source_depth: 0
    sensor_source_heading: 0
    sensor_source_pitch: 0
    sensor_source_roll: 0
    sensor_source_conductivity: 1
    sensor_source_temperature: 0
    sensor_available_speed: 0
    sensor_available_depth: 0
    sensor_available_heading: 0
    sensor_available_pitch: 0
    sensor_available_roll: 0
    sensor_available_conductivity: 0
    sensor_available_temperature: 0
    bin_1_distance: 307
    transmit_pulse_length: 216
    reference_layer_start: 80
    reference_layer_stop: 160
    false_target_threshold: 50
    low_latency_trigger: 0
    transmit_lag_distance: 21
    system_bandwidth: 0
    serial_number: 223
    ensemble_number: 2
    real_time_clock: [12, 1, 10, 16, 36, 15, 94]
    ensemble_start_time: 3535202175.9400000572204590
    ensemble_number_increment: 0
    bit_result_demod_1: 0
    bit_result_demod_0: 0
    bit_result_timing: 0
    speed_of_sound: 1483
    transducer_depth: 0
    heading: 33710
    pitch: 2739
    roll: -149
    salinity: 32
    temperature: 931
    mpt_minutes: 51
    mpt_seconds: 0.9500000000000000
    heading_stdev: 0
    pitch_stdev: 31
    roll_stdev: 15
    adc_transmit_current: 0
    adc_transmit_voltage: 10
    adc_ambient_temp: 0
    adc_pressure_plus: 0
    adc_pressure_minus: 0
    adc_attitude_temp: 0
    adc_attitude: 0
    adc_contamination_sensor: 0
    bus_error_exception: 0
    address_error_exception: 0
    illegal_instruction_exception: 0
    zero_divide_instruction: 0
    emulator_exception: 0
    unassigned_exception: 0
    watchdog_restart_occurred: 0
    battery_saver_power: 0
    pinging: 0
    cold_wakeup_occurred: 0
    unknown_wakeup_occurred: 0
    clock_read_error: 0
    unexpected_alarm: 0
    clock_jump_forward: 0
    clock_jump_backward: 0
    power_fail: 0
    spurious_dsp_interrupt: 0
    spurious_uart_interrupt: 0
    spurious_clock_interrupt: 0
    level_7_interrupt: 0
    pressure: 0
    pressure_variance: 0
    water_velocity_east: [-94, -94, -167, -454, -176, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_north: [252, 252, 222, 105, 41, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_up: [-339, -339, -341, -348, -136, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    error_velocity: [0, 0, 0, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    correlation_magnitude_beam1: [105, 121, 101, 99, 65, 51, 40, 33, 29, 19, 15, 13, 0, 0, 0]
    correlation_magnitude_beam2: [104, 122, 105, 86, 64, 61, 41, 30, 21, 18, 15, 15, 0, 0, 0]
    correlation_magnitude_beam3: [107, 102, 72, 46, 25, 16, 15, 0, 0, 0, 0, 0, 0, 0, 0]
    correlation_magnitude_beam4: [108, 108, 119, 103, 67, 51, 43, 36, 28, 28, 19, 24, 19, 18, 17]
    echo_intensity_beam1: [113, 95, 81, 76, 72, 71, 70, 68, 68, 68, 68, 67, 67, 66, 67]
    echo_intensity_beam2: [113, 99, 85, 76, 73, 72, 71, 70, 69, 69, 69, 68, 68, 68, 68]
    echo_intensity_beam3: [105, 80, 71, 67, 64, 63, 61, 61, 61, 60, 60, 60, 59, 59, 59]
    echo_intensity_beam4: [103, 82, 72, 65, 64, 62, 62, 62, 61, 61, 61, 61, 61, 60, 60]
    percent_good_3beam: [0, 0, 20, 100, 10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_transforms_reject: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_bad_beams: [0, 0, 0, 0, 90, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100]
    percent_good_4beam: [100, 100, 80, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  - _index: 3
    particle_object: AdcpaMGliderInstrumentParticle
    particle_type: adcpa_m_glider_instrument
    internal_timestamp: 3535202177.480000
    firmware_version: 34
    firmware_revision: 11
    sysconfig_frequency: 600
    sysconfig_beam_pattern: 1
    sysconfig_sensor_config: 0
    sysconfig_head_attached: 1
    sysconfig_vertical_orientation: 0
    sysconfig_beam_angle: 2
    sysconfig_beam_config: 4
    data_flag: 0
    lag_length: 13
    num_beams: 4
    num_cells: 15
    pings_per_ensemble: 10
    cell_length: 200
    blank_after_transmit: 88
    signal_processing_mode: 1
    low_corr_threshold: 64
    num_code_repetitions: 10
    percent_good_min: 0
    error_vel_threshold: 2000
    time_per_ping_minutes: 0
    time_per_ping_seconds: 0.0000000000000000
    coord_transform_type: 3
    coord_transform_tilts: 1
    coord_transform_beams: 1
    coord_transform_mapping: 1
    heading_alignment: 0
    heading_bias: 0
    sensor_source_speed: 0
    sensor_source_depth: 0
    sensor_source_heading: 0
    sensor_source_pitch: 0
    sensor_source_roll: 0
    sensor_source_conductivity: 1
    sensor_source_temperature: 0
    sensor_available_speed: 0
    sensor_available_depth: 0
    sensor_available_heading: 0
    sensor_available_pitch: 0
    sensor_available_roll: 0
    sensor_available_conductivity: 0
    sensor_available_temperature: 0
    bin_1_distance: 307
    transmit_pulse_length: 216
    reference_layer_start: 80
    reference_layer_stop: 160
    false_target_threshold: 50
    low_latency_trigger: 0
    transmit_lag_distance: 21
    system_bandwidth: 0
    serial_number: 223
    ensemble_number: 3
    real_time_clock: [12, 1, 10, 16, 36, 17, 48]
    ensemble_start_time: 3535202177.4800000190734863
    ensemble_number_increment: 0
    bit_result_demod_1: 0
    bit_result_demod_0: 0
    bit_result_timing: 0
    speed_of_sound: 1483
    transducer_depth: 1
    heading: 33710
    pitch: 2739
    roll: -149
    salinity: 32
    temperature: 931
    mpt_minutes: 51
    mpt_seconds: 0.9500000000000000
    heading_stdev: 0
    pitch_stdev: 31
    roll_stdev: 15
    adc_transmit_current: 0
    adc_transmit_voltage: 10
    adc_ambient_temp: 0
    adc_pressure_plus: 0
    adc_pressure_minus: 0
    adc_attitude_temp: 0
    adc_attitude: 0
    adc_contamination_sensor: 0
    bus_error_exception: 0
    address_error_exception: 0
    illegal_instruction_exception: 0
    zero_divide_instruction: 0
    emulator_exception: 0
    unassigned_exception: 0
    watchdog_restart_occurred: 0
    battery_saver_power: 0
    pinging: 0
    cold_wakeup_occurred: 0
    unknown_wakeup_occurred: 0
    clock_read_error: 0
    unexpected_alarm: 0
    clock_jump_forward: 0
    clock_jump_backward: 0
    power_fail: 0
    spurious_dsp_interrupt: 0
    spurious_uart_interrupt: 0
    spurious_clock_interrupt: 0
    level_7_interrupt: 0
    pressure: 0
    pressure_variance: 0
    water_velocity_east: [-42, -42, -76, -184, -121, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_north: [111, 111, 97, 42, 28, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_up: [-150, -150, -151, -141, -93, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    error_velocity: [0, 0, 0, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    correlation_magnitude_beam1: [106, 118, 105, 97, 72, 52, 45, 38, 22, 21, 20, 16, 0, 0, 0]
    correlation_magnitude_beam2: [111, 123, 100, 84, 65, 55, 42, 29, 21, 14, 13, 12, 0, 0, 0]
    correlation_magnitude_beam3: [97, 101, 71, 36, 17, 14, 12, 0, 0, 0, 0, 0, 0, 0, 0]
    correlation_magnitude_beam4: [102, 102, 126, 103, 81, 57, 46, 34, 23, 23, 22, 15, 20, 17, 15]
    echo_intensity_beam1: [117, 93, 82, 77, 74, 72, 69, 69, 68, 68, 68, 67, 67, 67, 67]
    echo_intensity_beam2: [121, 105, 83, 75, 73, 72, 70, 71, 69, 69, 68, 68, 68, 68, 68]
    echo_intensity_beam3: [107, 82, 71, 66, 64, 62, 61, 60, 60, 60, 59, 59, 60, 59, 59]
    echo_intensity_beam4: [104, 88, 73, 67, 63, 63, 62, 61, 61, 60, 61, 61, 60, 60, 60]
    percent_good_3beam: [0, 0, 20, 80, 50, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_transforms_reject: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_bad_beams: [0, 0, 0, 20, 50, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100]
    percent_good_4beam: [100, 100, 80, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  - _index: 4
    particle_object: AdcpaMGliderInstrumentParticle
    particle_type: adcpa_m_glider_instrument
    internal_timestamp: 3535202179.120000
    firmware_version: 34
    firmware_revision: 11
    sysconfig_frequency: 600
    sysconfig_beam_pattern: 1
    sysconfig_sensor_config: 0
    sysconfig_head_attached: 1
    sysconfig_vertical_orientation: 0
    sysconfig_beam_angle: 2
    sysconfig_beam_config: 4
    data_flag: 0
    lag_length: 13
    num_beams: 4
    num_cells: 15
    pings_per_ensemble: 10
    cell_length: 200
    blank_after_transmit: 88
    signal_processing_mode: 1
    low_corr_threshold: 64
    num_code_repetitions: 10
    percent_good_min: 0
    error_vel_threshold: 2000
    time_per_ping_minutes: 0
    time_per_ping_seconds: 0.0000000000000000
    coord_transform_type: 3
    coord_transform_tilts: 1
    coord_transform_beams: 1
    coord_transform_mapping: 1
    heading_alignment: 0
    heading_bias: 0
    sensor_source_speed: 0
    sensor_source_depth: 0
    sensor_source_heading: 0
    sensor_source_pitch: 0
    sensor_source_roll: 0
    sensor_source_conductivity: 1
    sensor_source_temperature: 0
    sensor_available_speed: 0
    sensor_available_depth: 0
    sensor_available_heading: 0
    sensor_available_pitch: 0
    sensor_available_roll: 0
    sensor_available_conductivity: 0
    sensor_available_temperature: 0
    bin_1_distance: 307
    transmit_pulse_length: 216
    reference_layer_start: 80
    reference_layer_stop: 160
    false_target_threshold: 50
    low_latency_trigger: 0
    transmit_lag_distance: 21
    system_bandwidth: 0
    serial_number: 223
    ensemble_number: 4
    real_time_clock: [12, 1, 10, 16, 36, 19, 12]
    ensemble_start_time: 3535202179.1199998855590820
    ensemble_number_increment: 0
    bit_result_demod_1: 0
    bit_result_demod_0: 0
    bit_result_timing: 0
    speed_of_sound: 1483
    transducer_depth: 1
    heading: 33710
    pitch: 2739
    roll: -149
    salinity: 32
    temperature: 931
    mpt_minutes: 51
    mpt_seconds: 0.9500000000000000
    heading_stdev: 0
    pitch_stdev: 31
    roll_stdev: 15
    adc_transmit_current: 0
    adc_transmit_voltage: 10
    adc_ambient_temp: 0
    adc_pressure_plus: 0
    adc_pressure_minus: 0
    adc_attitude_temp: 0
    adc_attitude: 0
    adc_contamination_sensor: 0
    bus_error_exception: 0
    address_error_exception: 0
    illegal_instruction_exception: 0
    zero_divide_instruction: 0
    emulator_exception: 0
    unassigned_exception: 0
    watchdog_restart_occurred: 0
    battery_saver_power: 0
    pinging: 0
    cold_wakeup_occurred: 0
    unknown_wakeup_occurred: 0
    clock_read_error: 0
    unexpected_alarm: 0
    clock_jump_forward: 0
    clock_jump_backward: 0
    power_fail: 0
    spurious_dsp_interrupt: 0
    spurious_uart_interrupt: 0
    spurious_clock_interrupt: 0
    level_7_interrupt: 0
    pressure: 0
    pressure_variance: 0
    water_velocity_east: [-95, -95, -151, -456, -639, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_north: [253, 253, 230, 106, 151, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    water_velocity_up: [-341, -341, -342, -350, -494, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    error_velocity: [0, 0, 0, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768, -32768]
    correlation_magnitude_beam1: [112, 111, 105, 105, 52, 43, 43, 31, 24, 17, 16, 14, 0, 0, 0]
    correlation_magnitude_beam2: [103, 121, 100, 92, 63, 58, 52, 25, 18, 17, 15, 12, 0, 0, 0]
    correlation_magnitude_beam3: [101, 119, 78, 37, 25, 16, 14, 0, 0, 0, 0, 0, 0, 0, 0]
    correlation_magnitude_beam4: [102, 102, 123, 97, 82, 63, 42, 37, 25, 25, 22, 14, 16, 16, 15]
    echo_intensity_beam1: [116, 97, 83, 77, 75, 70, 69, 68, 68, 68, 68, 68, 67, 67, 66]
    echo_intensity_beam2: [124, 111, 83, 77, 75, 72, 71, 70, 69, 69, 68, 68, 68, 68, 68]
    echo_intensity_beam3: [110, 82, 78, 67, 64, 62, 61, 60, 61, 60, 59, 59, 59, 59, 59]
    echo_intensity_beam4: [108, 84, 71, 66, 64, 62, 61, 61, 61, 61, 60, 60, 60, 60, 60]
    percent_good_3beam: [0, 0, 10, 100, 10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_transforms_reject: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
    percent_bad_beams: [0, 0, 0, 0, 90, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100]
    percent_good_4beam: [100, 100, 90, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
