"""Analysis benchmark: seconds to analyse a 20 s bag at the stack's rates (target under 2 s).

Builds the bag with the analysis tests' factory (real CDR through the recorder's writer):
sim/state and /clock at 1 kHz, mocap/pose 500 Hz, motor/state 200 Hz, brakes every 0.25 s, plus
the 1 kHz topics the analysis does not read (encoder, hw/motor/feedback, hw/motor/command,
motor/torque_setpoint), so chunks hold what a stack bag holds. Then times: reading + metrics
(analyze_bag), the plots, and the whole CLI (analyze BAG --out DIR) in this process.
"""

import pathlib
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]


def build(path):
    from rclpy.serialization import serialize_message

    from robbit_analysis import synthetic as factory
    from robbit_msgs.msg import EncoderState, HwMotorCommand, HwMotorFeedback, MotorCommand

    writer = factory.write_run_bag(
        path,
        brake_times=factory.periodic_brakes(strides=(0.25,)),
        rate=1000.0,
        mocap=True,
        close=False,
    )
    extra = {
        '/robbit/encoder': EncoderState,
        '/robbit/hw/motor/feedback': HwMotorFeedback,
        '/robbit/hw/motor/command': HwMotorCommand,
        '/robbit/motor/torque_setpoint': MotorCommand,
    }
    for topic, cls in extra.items():
        type_name = f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'
        writer.add_topic(topic, type_name)
        data = serialize_message(cls())
        for i in range(20001):
            writer.write(topic, data, i * 1_000_000)
    writer.close()


def main() -> None:
    from robbit_analysis import analyze

    with tempfile.TemporaryDirectory() as tmp:
        bag = pathlib.Path(tmp) / 'stack_20s.mcap'
        t0 = time.perf_counter()
        build(bag)
        print(
            f'built a 20 s bag: {bag.stat().st_size / 1e6:.1f} MB in '
            f'{time.perf_counter() - t0:.1f} s'
        )
        t0 = time.perf_counter()
        entry, series, figures, cube = analyze.analyze_bag(bag)
        t_read = time.perf_counter() - t0
        from robbit_analysis import plots

        t0 = time.perf_counter()
        out = pathlib.Path(tmp) / 'out'
        out.mkdir()
        plots.plot_timeseries(series, figures, out / 'ts.png')
        plots.plot_cycles(series, figures, out / 'cy.png')
        plots.plot_speed_vs_impulse([entry], out / 'sv.png', cube)
        t_plots = time.perf_counter() - t0
        t0 = time.perf_counter()
        analyze.main([str(bag), '--out', str(out)])
        t_cli = time.perf_counter() - t0
        print(
            f'analysis of a 20 s bag: read + metrics {t_read:.2f} s (target < 2 s), '
            f'plots {t_plots:.2f} s, whole CLI {t_cli:.2f} s '
            f'({len(series.t)} trajectory samples, {figures.total_hops} brakes)'
        )


if __name__ == '__main__':
    main()
