//! The slope a master ramps a signal with: given the value at t, the same secant to the bit,
//! and the sinusoid's value at t + h handed on for the next step.

use quell_spec::signal::Signal;

fn sine(start: f64, stop: Option<f64>) -> Signal {
    Signal::Sine {
        amplitude: 10.0,
        omega: 628.3185307179587,
        phase: 0.3,
        offset: 0.1,
        start,
        stop,
    }
}

/// Whether the step starting at t lies in the sinusoid's window.
type Smooth = fn(f64) -> bool;

#[test]
fn the_slope_from_a_given_value_is_the_secant_bit_for_bit() {
    let h = 1e-3;
    // (signal, the steps [t, t + h] over which it is one smooth sinusoid)
    let cases: [(Signal, Smooth); 2] = [
        (sine(0.0, None), |_| true),
        (sine(0.5, Some(2.0)), |t| t >= 0.5 && t + 1e-3 <= 2.0),
    ];
    for (s, smooth) in cases {
        for n in 0..3000 {
            let t = n as f64 * h;
            let (slope, ahead) = s.step_slope_from(t, h, s.value(t));
            assert_eq!(slope.to_bits(), s.step_slope(t, h).to_bits(), "t = {t}");
            match ahead {
                Some(v) => {
                    assert!(smooth(t), "t = {t}");
                    assert_eq!(v.to_bits(), s.value(t + h).to_bits(), "t = {t}");
                }
                None => assert!(!smooth(t), "a smooth step at t = {t} hands nothing on"),
            }
        }
    }
}

#[test]
fn a_step_signal_hands_nothing_on_and_keeps_its_one_sided_slope() {
    let s = Signal::Step {
        time: 1.0,
        after: 2.0,
        before: 0.0,
    };
    for t in [0.0, 0.999, 1.0, 3.0] {
        let (slope, ahead) = s.step_slope_from(t, 0.01, s.value(t));
        assert_eq!(slope, s.step_slope(t, 0.01));
        assert_eq!(ahead, None);
    }
}
