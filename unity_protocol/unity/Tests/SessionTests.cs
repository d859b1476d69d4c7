using System.Collections.Generic;
using Bcssn.Sim.Protocol;
using Bcssn.Sim.Session;
using NUnit.Framework;

namespace Bcssn.Sim.Tests
{
    /// <summary>The session state machine against an in-memory transport and a fake server.</summary>
    [TestFixture]
    public class SessionTests
    {
        private const string World = "unity-test";
        private InMemoryTransport transport;
        private FakeServer server;
        private ManualClock clock;
        private List<SessionState> states;

        [SetUp]
        public void SetUp()
        {
            transport = new InMemoryTransport();
            server = new FakeServer(transport, World);
            server.Start();
            clock = new ManualClock();
            states = new List<SessionState>();
        }

        [Test]
        public void HandshakeMapAndLockstepSteps()
        {
            BcssnSession session = NewSession(SteppingMode.Lockstep);
            Assert.IsTrue(session.Connect());
            Assert.AreEqual(SessionState.Connected, session.State);
            Assert.AreEqual("fake", session.ServerInfo.ServerId);
            Assert.IsTrue(transport.Tokens.Contains(Keys.Alive(World)), "liveliness token held");
            Assert.IsTrue(session.SendMap(Map()));
            Assert.AreEqual(1, server.MapsReceived);

            StepResult result = session.Step(ObservationAt(5));
            Assert.IsFalse(result.IsFallback);
            Assert.AreEqual(5, result.Action.Step);
            Assert.AreEqual(500.0, result.Action.Controls.DriveForceN);
            Assert.AreEqual(SessionState.Stepping, session.State);
            CollectionAssert.AreEqual(new[] { SessionState.Handshaking, SessionState.Connected, SessionState.Stepping }, states);
            Assert.IsTrue(session.EndEpisode(new EpisodeEnd { WorldId = World, Scenario = "test", Steps = 1 }));

            session.Dispose();
            Assert.IsFalse(transport.Tokens.Contains(Keys.Alive(World)), "token released on dispose");
        }

        [Test]
        public void ATimeoutGivesTheBrakeToStopFallback()
        {
            BcssnSession session = Connected(SteppingMode.Lockstep);
            var fallbacks = new List<StepResult>();
            session.FallbackUsed += fallbacks.Add;
            server.Stalled = true;

            Observation observation = ObservationAt(1, 8.0);
            StepResult result = session.Step(observation);
            Assert.IsTrue(result.IsFallback);
            Assert.AreEqual(FallbackReason.Timeout, result.Reason);
            Assert.AreEqual(0.0, result.Action.Controls.DriveForceN);
            Assert.AreEqual(new VehicleParams().MaxBrakeForceN, result.Action.Controls.BrakeForceN);
            Assert.AreEqual(0.0, result.Action.Controls.SteeringRad);
            Assert.AreEqual(1, session.TimeoutCount);
            Assert.AreEqual(1, fallbacks.Count);
            AssertBrakesToAStop(result.Action, observation);
            Assert.AreEqual(SessionState.Connected, session.State, "one timeout is not yet a lost server");
        }

        [Test]
        public void ConsecutiveTimeoutsReconnectWithBackoffAndResendTheMap()
        {
            BcssnSession session = Connected(SteppingMode.Lockstep);
            session.SendMap(Map());
            server.Stalled = true;
            for (int i = 0; i < 3; i++) session.Step(ObservationAt(i));
            Assert.AreEqual(SessionState.Reconnecting, session.State);
            Assert.AreEqual(3, session.ConsecutiveTimeouts);

            server.Stop();
            int hellos = transport.QueriesTo(Keys.Hello(World));
            Assert.AreEqual(FallbackReason.NotConnected, session.Step(ObservationAt(3)).Reason);
            Assert.AreEqual(hellos + 1, transport.QueriesTo(Keys.Hello(World)), "first reconnect attempt at once");
            session.Step(ObservationAt(4));
            Assert.AreEqual(hellos + 1, transport.QueriesTo(Keys.Hello(World)), "no attempt before the backoff elapsed");
            clock.Advance(0.5);
            session.Step(ObservationAt(5));
            Assert.AreEqual(hellos + 2, transport.QueriesTo(Keys.Hello(World)), "second attempt after the initial 0.5 s");
            clock.Advance(0.5);
            session.Step(ObservationAt(6));
            Assert.AreEqual(hellos + 2, transport.QueriesTo(Keys.Hello(World)), "the backoff doubled to 1 s");

            server.Stalled = false;
            server.Restart();
            clock.Advance(0.5);
            StepResult result = session.Step(ObservationAt(7));
            Assert.IsFalse(result.IsFallback, "the server came back");
            Assert.AreEqual(SessionState.Stepping, session.State);
            Assert.AreEqual(1, session.ReconnectCount);
            Assert.AreEqual(2, server.MapsReceived, "the map was sent again after the reconnect");
        }

        [Test]
        public void ARefusedMapIsRetriedWithBackoff()
        {
            BcssnSession session = Connected(SteppingMode.Lockstep);
            var errors = new List<ErrorMessage>();
            session.ServerError += errors.Add;
            server.RefuseMaps = true;
            Assert.IsFalse(session.SendMap(Map()));
            Assert.AreEqual(SessionState.Reconnecting, session.State);
            Assert.AreEqual(ErrorCode.Invalid, errors[0].Code);

            int hellos = transport.QueriesTo(Keys.Hello(World));
            Assert.AreEqual(FallbackReason.NotConnected, session.Step(ObservationAt(0)).Reason);
            Assert.AreEqual(hellos, transport.QueriesTo(Keys.Hello(World)), "waits for the backoff");
            server.RefuseMaps = false;
            clock.Advance(0.5);
            Assert.IsFalse(session.Step(ObservationAt(1)).IsFallback);
            Assert.AreEqual(1, server.MapsReceived);
        }

        [Test]
        public void AServerThatForgotTheWorldIsRejoinedWithinTheStep()
        {
            BcssnSession session = Connected(SteppingMode.Lockstep);
            session.SendMap(Map());
            var errors = new List<ErrorMessage>();
            session.ServerError += errors.Add;
            server.Restart();

            StepResult result = session.Step(ObservationAt(9));
            Assert.IsFalse(result.IsFallback);
            Assert.AreEqual(9, result.Action.Step);
            Assert.AreEqual(ErrorCode.UnknownWorld, errors[0].Code);
            Assert.AreEqual(2, server.MapsReceived);
            Assert.AreEqual(1, session.ReconnectCount);
        }

        [Test]
        public void AnotherMajorVersionIsRefusedForGood()
        {
            server.ProtocolVersion = "2.0.0";
            BcssnSession session = NewSession(SteppingMode.Lockstep);
            VersionMismatchException refusal = null;
            session.VersionRefused += e => refusal = e;

            Assert.IsFalse(session.Connect());
            Assert.AreEqual(SessionState.VersionRefused, session.State);
            Assert.IsNotNull(refusal);
            Assert.AreEqual("2.0.0", refusal.TheirVersion);

            clock.Advance(60);
            int hellos = transport.QueriesTo(Keys.Hello(World));
            StepResult result = session.Step(ObservationAt(0, 5.0));
            Assert.AreEqual(FallbackReason.NotConnected, result.Reason);
            Assert.AreEqual(hellos, transport.QueriesTo(Keys.Hello(World)), "no retry after a version refusal");
        }

        [Test]
        public void AServerRefusingOurVersionIsAVersionRefusal()
        {
            BcssnSession session = NewSession(SteppingMode.Lockstep);
            session.Connect();
            var hello = new WorldHello { WorldId = World, ProtocolVersion = "0.9.0" };
            var refusing = new BcssnSession(transport, new SessionSettings { Hello = hello }, clock);
            Assert.IsFalse(refusing.Connect());
            Assert.AreEqual(SessionState.VersionRefused, refusing.State);
            StringAssert.Contains("not compatible", refusing.Refusal.Detail);
        }

        [Test]
        public void AnotherMinorVersionIsAccepted()
        {
            server.ProtocolVersion = "1.9.2";
            BcssnSession session = NewSession(SteppingMode.Lockstep);
            Assert.IsTrue(session.Connect());
            Assert.IsFalse(session.Step(ObservationAt(0)).IsFallback);
        }

        [Test]
        public void ARefusedObservationIsReportedAndBrakes()
        {
            BcssnSession session = Connected(SteppingMode.Lockstep);
            var errors = new List<ErrorMessage>();
            session.ServerError += errors.Add;
            StepResult result = session.Step(ObservationAt(4, -1.0));
            Assert.AreEqual(FallbackReason.Refused, result.Reason);
            Assert.AreEqual(ErrorCode.Invalid, errors[0].Code);
            Assert.AreEqual(4, errors[0].Step);
            Assert.AreEqual(0, session.ConsecutiveTimeouts, "a refusal is not a timeout");
        }

        [Test]
        public void ErrorsPutOnTheErrorKeyAreRaisedOnTheNextStep()
        {
            BcssnSession session = Connected(SteppingMode.Lockstep);
            var errors = new List<ErrorMessage>();
            session.ServerError += errors.Add;
            server.PublishError(ErrorCode.NoMap, "send a map");
            Assert.AreEqual(0, errors.Count, "not raised on the transport's thread");
            session.Step(ObservationAt(0));
            Assert.AreEqual(ErrorCode.NoMap, errors[0].Code);
        }

        [Test]
        public void StreamingTakesTheLatestActionAndBrakesWhenItIsStale()
        {
            BcssnSession session = Connected(SteppingMode.Streaming);
            StepResult first = session.Step(ObservationAt(0));
            Assert.IsFalse(first.IsFallback, "the fake server answers a put at once");
            Assert.AreEqual(0, first.Action.Step);
            Assert.AreEqual(0, transport.QueriesTo(Keys.Step(World)), "streaming never queries step");

            server.Stalled = true;
            clock.Advance(0.2);
            StepResult held = session.Step(ObservationAt(1));
            Assert.IsFalse(held.IsFallback, "a 0.2 s old action is still applied");
            Assert.AreEqual(0, held.Action.Step);
            clock.Advance(0.4);
            StepResult stale = session.Step(ObservationAt(2));
            Assert.AreEqual(FallbackReason.Timeout, stale.Reason);
            Assert.AreEqual(3, server.ObservationsReceived);
        }

        [Test]
        public void NoServerAtAllMeansReconnectingAndFallbacks()
        {
            server.Stop();
            BcssnSession session = NewSession(SteppingMode.Lockstep);
            Assert.IsFalse(session.Connect());
            Assert.AreEqual(SessionState.Reconnecting, session.State);
            Assert.AreEqual(FallbackReason.NotConnected, session.Step(ObservationAt(0)).Reason);
        }

        [Test]
        public void AnObservationWithANaNIsRefusedBeforeSending()
        {
            BcssnSession session = Connected(SteppingMode.Lockstep);
            Observation observation = ObservationAt(0);
            observation.Ego.YawRad = double.NaN;
            var error = Assert.Throws<ProtocolException>(() => session.Step(observation));
            Assert.AreEqual("ego.yaw_rad", error.Field);
        }

        private BcssnSession NewSession(SteppingMode mode)
        {
            var settings = new SessionSettings { Hello = new WorldHello { WorldId = World, WorldName = "test", Mode = mode } };
            var session = new BcssnSession(transport, settings, clock);
            session.StateChanged += (previous, next) => states.Add(next);
            return session;
        }

        private BcssnSession Connected(SteppingMode mode)
        {
            BcssnSession session = NewSession(mode);
            Assert.IsTrue(session.Connect());
            return session;
        }

        private static Observation ObservationAt(long step, double speedMps = 8.0)
        {
            return new Observation
            {
                WorldId = World, EpisodeId = 1, Step = step, SimTimeS = step * 0.1,
                Ego = new EgoState { XM = step, YM = 2.0, YawRad = 0.5, VxMps = speedMps },
            };
        }

        private static MapMessage Map()
        {
            return new MapMessage
            {
                WorldId = World, EpisodeId = 1,
                Lanes = new List<Lane>
                {
                    new Lane
                    {
                        LaneId = "l0",
                        Centerline = new List<Point2> { new Point2(0, 0), new Point2(100, 0) },
                        LeftBoundary = new List<Point2> { new Point2(0, 1.75), new Point2(100, 1.75) },
                        RightBoundary = new List<Point2> { new Point2(0, -1.75), new Point2(100, -1.75) },
                    },
                },
            };
        }

        private static void AssertBrakesToAStop(ActionMessage action, Observation observation)
        {
            double speedMps = observation.Ego.VxMps;
            Assert.AreEqual(ActionMessage.TrajectorySteps, action.TrajectoryEgo.Count);
            double previous = 0, previousStep = speedMps * 0.1;
            foreach (Waypoint point in action.TrajectoryEgo)
            {
                double stepLength = point.XM - previous;
                Assert.GreaterOrEqual(stepLength, 0.0, "never backwards");
                Assert.LessOrEqual(stepLength, previousStep + 1e-9, "never faster");
                Assert.AreEqual(0.0, point.YM);
                previousStep = stepLength;
                previous = point.XM;
            }
            double decel = new VehicleParams().MaxBrakeForceN / new VehicleParams().MassKg;
            Assert.AreEqual(speedMps * speedMps / (2 * decel), action.TrajectoryEgo[11].XM, 1e-9, "stopped after v^2 / 2a");
            Assert.AreEqual(observation.Ego.XM + action.TrajectoryEgo[11].XM * System.Math.Cos(observation.Ego.YawRad), action.TrajectoryWorld[11].XM, 1e-9);
            Assert.AreEqual(observation.Ego.YM + action.TrajectoryEgo[11].XM * System.Math.Sin(observation.Ego.YawRad), action.TrajectoryWorld[11].YM, 1e-9);
        }
    }
}
