//! How a process is run: it builds its shape from a narrow [`StageSetup`] (the scenario, the
//! timing, its own arguments and its ports) and hands it to [`run`]; the runner of that
//! shape owns the loop, the run context and everything around the domain decision.

use super::ProcessArgs;
use super::context::{ProcessContext, pipeline_qos, run_process};
use super::device_source::{DevicePacedSource, serve_device_source};
use super::side_output::SideOutput;
use super::sink::{Sink, serve_sink};
use super::stage::{
    JoinStage, PacedSource, Stage, serve_join_stage, serve_paced_source, serve_stage,
};
use crate::faults::{DataLimits, InputMonitor, MonitorConfig};
use crate::graph::{ProcessId, Topic, TopicId, check_port};
use crate::ipc::{BoxError, IpcNode, Message, TopicPublisher, TopicQos, TopicSubscriber};
use dimu_core::scenario::Scenario;
use dimu_core::timing::SampleTiming;
use std::process::ExitCode;

/// What a process's stage is built from: not the run context, only what a domain decision
/// may need.
pub struct StageSetup<'a> {
    pub scenario: &'a Scenario,
    pub timing: SampleTiming,
    pub args: &'a ProcessArgs,
    pub ports: Ports<'a>,
}

impl StageSetup<'_> {
    /// The pipeline's checks for one input of this run (its period and data limits), for a
    /// shape that checks its inputs itself (the recorder).
    pub fn input_monitor(&self) -> InputMonitor {
        InputMonitor::new(MonitorConfig::for_timing(
            self.timing,
            DataLimits::for_scenario(self.scenario),
        ))
    }
}

/// The process's ports on the pipeline, for a shape whose inputs are not fixed at compile
/// time (the recorder reads every topic): each is checked against the process's row of the
/// graph.
pub struct Ports<'a> {
    process: ProcessId,
    node: &'a IpcNode,
}

impl Ports<'_> {
    /// A subscriber of `topic` with `qos`; refused if the process's row of the graph does not
    /// list `topic` among its inputs.
    pub fn subscriber<T: Message>(
        &self,
        topic: Topic<T>,
        qos: &TopicQos,
    ) -> Result<TopicSubscriber<T>, BoxError> {
        check_port(self.process, topic.id, true)?;
        Ok(TopicSubscriber::new(self.node, topic.name(), qos)?)
    }

    /// A publisher of `topic` for the stage to own ([`SideOutput`]), beside its shape's
    /// output; refused unless the graph names the process the topic's publisher.
    pub fn side_output<T: Message + Default>(
        &self,
        topic: Topic<T>,
    ) -> Result<SideOutput<T>, BoxError> {
        check_port(self.process, topic.id, false)?;
        let publisher = TopicPublisher::new(self.node, topic.name(), &pipeline_qos())?;
        Ok(SideOutput::new(topic.id, publisher))
    }

    /// The node, for subscribing to `topics` in one go (the recorder, to every topic);
    /// refused unless the process's row of the graph lists each of them among its inputs.
    pub fn node_reading(&self, topics: &[TopicId]) -> Result<&IpcNode, BoxError> {
        for &topic in topics {
            check_port(self.process, topic, true)?;
        }
        Ok(self.node)
    }
}

type Serve = Box<dyn FnOnce(&mut ProcessContext) -> Result<(), BoxError>>;

/// A process's shape, ready to be served: built by one of the constructors, one per shape.
pub struct Runner {
    process: ProcessId,
    serve: Serve,
}

impl Runner {
    /// Answers each sample of one input with one output ([`Stage`]).
    pub fn stage<S: Stage + 'static>(stage: S) -> Runner {
        Runner {
            process: S::PROCESS,
            serve: Box::new(move |ctx| serve_stage(ctx, stage)),
        }
    }

    /// Joins two inputs ([`JoinStage`]).
    pub fn join_stage<S: JoinStage + 'static>(stage: S) -> Runner {
        Runner {
            process: S::PROCESS,
            serve: Box::new(move |ctx| serve_join_stage(ctx, stage)),
        }
    }

    /// Paced by the sample clock ([`PacedSource`]).
    pub fn paced_source<S: PacedSource + 'static>(source: S) -> Runner {
        Runner {
            process: S::PROCESS,
            serve: Box::new(move |ctx| serve_paced_source(ctx, source)),
        }
    }

    /// Paced by its devices ([`DevicePacedSource`]).
    pub fn device_source<S: DevicePacedSource + 'static>(source: S) -> Runner {
        Runner {
            process: S::PROCESS,
            serve: Box::new(move |ctx| serve_device_source(ctx, source)),
        }
    }

    /// Takes every message of `inputs` and answers none ([`Sink`]).
    pub fn sink<S: Sink + 'static>(inputs: S::Inputs, sink: S) -> Runner
    where
        S::Inputs: 'static,
    {
        Runner {
            process: S::PROCESS,
            serve: Box::new(move |ctx| serve_sink(ctx, inputs, sink)),
        }
    }
}

/// Runs `process`: sets it up (placement, real time, ports), builds its shape with `make`
/// and serves it until the end of the run. Any error ends the process with a message naming
/// it and exit status 1.
pub fn run(
    process: ProcessId,
    make: impl FnOnce(&StageSetup) -> Result<Runner, BoxError>,
) -> ExitCode {
    run_process(process, |ctx| {
        let runner = make(&StageSetup {
            scenario: &ctx.scenario,
            timing: ctx.timing,
            args: &ctx.args,
            ports: Ports {
                process,
                node: &ctx.node,
            },
        })?;
        if runner.process != process {
            return Err(format!(
                "process {} was given the stage of {}",
                process.name(),
                runner.process.name()
            )
            .into());
        }
        (runner.serve)(ctx)
    })
}

/// Runs a [`Stage`] as its process.
pub fn run_stage<S: Stage + 'static>(
    make: impl FnOnce(&StageSetup) -> Result<S, BoxError>,
) -> ExitCode {
    run(S::PROCESS, |setup| make(setup).map(Runner::stage))
}

/// Runs a [`JoinStage`] as its process.
pub fn run_join_stage<S: JoinStage + 'static>(
    make: impl FnOnce(&StageSetup) -> Result<S, BoxError>,
) -> ExitCode {
    run(S::PROCESS, |setup| make(setup).map(Runner::join_stage))
}

/// Runs a [`PacedSource`] as its process.
pub fn run_paced_source<S: PacedSource + 'static>(
    make: impl FnOnce(&StageSetup) -> Result<S, BoxError>,
) -> ExitCode {
    run(S::PROCESS, |setup| make(setup).map(Runner::paced_source))
}

/// Runs a [`Sink`] as its process: `make` subscribes its inputs and builds it.
pub fn run_sink<S: Sink + 'static>(
    make: impl FnOnce(&StageSetup) -> Result<(S::Inputs, S), BoxError>,
) -> ExitCode
where
    S::Inputs: 'static,
{
    run(S::PROCESS, |setup| {
        make(setup).map(|(inputs, sink)| Runner::sink(inputs, sink))
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph;
    use crate::ipc::{RunFiles, ServiceNames};

    /// A process's ports come from its row of the graph: a side output of a topic another
    /// process publishes is refused at start, naming both; one the process publishes goes
    /// out in place and is taken by a subscriber.
    #[test]
    fn ports_follow_the_graph() {
        let names = ServiceNames::unique("ports").unwrap();
        let _files = RunFiles::new(&names);
        let node = IpcNode::new("ports", names).unwrap();
        let motor = Ports {
            process: ProcessId::Motor,
            node: &node,
        };
        let refused = motor.side_output(graph::ESTIMATE).err().unwrap();
        assert_eq!(
            refused.to_string(),
            "motor publishes estimate, whose publisher in the graph is filter \
             (dimu_runtime::topic_table!)"
        );
        assert!(motor.subscriber(graph::ESTIMATE, &pipeline_qos()).is_err());
        let subscriber = motor
            .subscriber(graph::SENSOR_SAMPLE, &pipeline_qos())
            .unwrap();
        let acquisition = Ports {
            process: ProcessId::Acquisition,
            node: &node,
        };
        let mut side = acquisition.side_output(graph::SENSOR_SAMPLE).unwrap();
        side.publish(|m| m.sample_index = 7);
        assert_eq!((side.published(), side.failures()), (1, 0));
        let taken = subscriber
            .take()
            .unwrap()
            .expect("the side output's message");
        assert_eq!(taken.sample_index, 7);
    }
}
